"""The answer constraint: the GBNF grammar accepts exactly the valid answers, and the providers
send the same JSON schema."""

from __future__ import annotations

import json
import re

import pytest

from rapt.diagnose import DEFAULT_TAXONOMY, parse_ranking
from rapt.diagnose.constrained import answer_grammar, answer_schema
from rapt.diagnose.providers import Anthropic, OpenAICompatible

_TOKEN = re.compile(r'\s*(?:(?P<lit>"(?:[^"\\]|\\.)*")|(?P<cls>\[(?:[^\]\\]|\\.)*\])'
                    r"|(?P<name>[a-zA-Z][\w-]*)|(?P<op>[|()?*+]))")  # fmt: skip


def _grammar_regex(gbnf: str) -> re.Pattern:
    """A regex equal to a non-recursive GBNF grammar (literals, classes, |, (), ?, *, +)."""
    rules = {}
    for line in gbnf.strip().splitlines():
        name, body = line.split("::=", 1)
        rules[name.strip()] = body

    def expand(name: str, depth: int = 0) -> str:
        assert depth < 20, "recursive grammar"
        out, pos, body = [], 0, rules[name]
        while pos < len(body.rstrip()):
            m = _TOKEN.match(body, pos)
            assert m, f"cannot read {body[pos:]!r}"
            pos = m.end()
            if m["lit"]:
                out.append(re.escape(json.loads(m["lit"])))
            elif m["cls"]:
                out.append(m["cls"])
            elif m["name"]:
                out.append(f"(?:{expand(m['name'], depth + 1)})")
            else:
                out.append(m["op"])
        return "".join(out)

    return re.compile(expand("root"), re.S)


def _answer(keys, reasons=("a", "b", "c"), sep=" ") -> str:
    items = [{"key": k, "reasoning": r} for k, r in zip(keys, reasons, strict=True)]
    return json.dumps({"ranking": items}, separators=("," + sep.strip(" "), ": "))


@pytest.fixture(scope="module")
def grammar():
    return _grammar_regex(answer_grammar(DEFAULT_TAXONOMY))


def test_grammar_accepts_every_valid_answer(grammar):
    """Every taxonomy key in every position, compact or spaced JSON, escaped reasoning."""
    keys = [c.key for c in DEFAULT_TAXONOMY]
    for i, k in enumerate(keys):
        triple = [k, keys[(i + 1) % len(keys)], keys[(i + 2) % len(keys)]]
        assert grammar.fullmatch(_answer(triple))
        assert grammar.fullmatch(json.dumps({"ranking": [{"key": t, "reasoning": ""}
                                                         for t in triple]}))  # fmt: skip
    assert grammar.fullmatch(_answer(keys[:3], ('said "slip"', "a\\b", "tab\tnot escaped?")[:2]
                                     + ("ok",)))  # fmt: skip


@pytest.mark.parametrize("bad", [
    '{"ranking": [{"key": "sensor_bias", "reasoning": "a"}]}',                       # one entry
    '{"ranking": [{"key": "sensor_bias", "reasoning": "a"}, {"key": "sensor_bias", "reasoning": '
    '"b"}, {"key": "push", "reasoning": "c"}]}',                                     # unknown key
    '{"ranking": [{"id": 5, "reasoning": "a"}, {"id": 6, "reasoning": "b"}, {"id": 7, '
    '"reasoning": "c"}]}',                                                           # ids, not keys
    'Sure! {"ranking": []}',                                                         # prose
    '{"ranking": [{"key": "sensor_bias", "reasoning": "a", "x": 1}, {"key": "sensor_bias", '
    '"reasoning": "b"}, {"key": "imu_frame", "reasoning": "c"}]}',                   # extra field
    '{"ranking": [{"key": "sensor_bias", "reasoning": "line\nbreak"}, {"key": "imu_frame", '
    '"reasoning": "b"}, {"key": "imu_frame", "reasoning": "c"}]}',                   # raw newline
])  # fmt: skip
def test_grammar_refuses_anything_else(grammar, bad):
    """Wrong count, unknown keys, ids, prose, extra fields, unescaped control characters."""
    assert not grammar.fullmatch(bad)


def test_every_grammar_answer_parses_to_taxonomy_keys(grammar):
    """What the grammar lets through always parses to known causes in the given order."""
    text = _answer(["imu_frame", "external_push", "sensor_bias"])
    assert grammar.fullmatch(text)
    assert [r["key"] for r in parse_ranking(text, DEFAULT_TAXONOMY)] == [
        "imu_frame", "external_push", "sensor_bias"]


def test_schema_lists_exactly_the_taxonomy_keys_and_three_entries():
    """The JSON schema: an enum of the keys, exactly 3 items, no other fields."""
    s = answer_schema(DEFAULT_TAXONOMY)
    ranking = s["properties"]["ranking"]
    assert ranking["minItems"] == ranking["maxItems"] == 3
    assert ranking["items"]["properties"]["key"]["enum"] == [c.key for c in DEFAULT_TAXONOMY]
    assert ranking["items"]["additionalProperties"] is False and s["additionalProperties"] is False


def test_openai_and_anthropic_requests_carry_the_same_schema():
    """OpenAI-compatible: response_format json_schema (strict); Anthropic: a forced tool."""
    want = answer_schema(DEFAULT_TAXONOMY)
    body = OpenAICompatible("m").body([{"type": "text", "text": "p"}])
    assert body["response_format"]["json_schema"]["schema"] == want
    assert body["response_format"]["json_schema"]["strict"] is True
    body = Anthropic("m").body([{"type": "text", "text": "p"}])
    assert body["tools"][0]["input_schema"] == want
    assert body["tool_choice"] == {"type": "tool", "name": body["tools"][0]["name"]}


def test_anthropic_tool_answer_is_read(monkeypatch):
    """A tool_use block's input is the answer, and it parses."""
    import rapt.diagnose.providers as prov

    answer = {"ranking": [{"key": k, "reasoning": "r"} for k in
                          ("motor_failure", "actuator_gain_loss", "payload_mismatch")]}  # fmt: skip
    monkeypatch.setenv("ANTHROPIC_API_KEY", "k")
    monkeypatch.setattr(prov, "_post", lambda *a, **k: {"content": [
        {"type": "tool_use", "name": "report_diagnosis", "input": answer}]})
    text = Anthropic("m").complete("p", [])
    assert [r["key"] for r in parse_ranking(text, DEFAULT_TAXONOMY)][0] == "motor_failure"


def test_user_taxonomy_changes_the_grammar():
    """A custom taxonomy's keys, and only those, are in the grammar."""
    from rapt.diagnose.taxonomy import Cause

    tax = [Cause(1, "slip", "Slip", ""), Cause(2, "shove", "Shove", "")]
    g = _grammar_regex(answer_grammar(tax))
    assert g.fullmatch(_answer(["slip", "shove", "slip"]))
    assert not g.fullmatch(_answer(["slip", "shove", "sensor_bias"]))
