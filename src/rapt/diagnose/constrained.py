"""The one answer format every language model is held to, as a JSON schema and a GBNF grammar.

An answer is ``{"ranking": [{"key": K, "reasoning": "..."} x 3]}`` with each ``K`` a key of the
taxonomy. The same constraint is given to every provider in the form it understands:

* llama-cpp-python: :func:`answer_grammar`, a GBNF grammar for grammar-constrained decoding, so
  the model cannot emit anything else;
* OpenAI-compatible servers: :func:`answer_schema` as ``response_format`` (``json_schema``,
  strict), which vLLM, llama.cpp's server and Ollama also honour;
* Anthropic: the same schema as the input schema of a forced tool call.

The grammar is regular (no recursion), so it can be checked exactly; the three keys are not
forced to differ (that would need every ordered triple), :func:`rapt.diagnose.parse_ranking` keeps
the first of a repeated key and the diagnosis fills the ranking from the classifier.
"""

from __future__ import annotations

import json
from typing import Any

from rapt.diagnose.taxonomy import Cause

REASONING_MAX = 300
"""Longest reasoning string the schema allows (characters)."""


def answer_schema(taxonomy: list[Cause]) -> dict[str, Any]:
    """JSON schema of the answer: exactly three ``{"key", "reasoning"}`` objects."""
    item = {
        "type": "object",
        "properties": {
            "key": {"type": "string", "enum": [c.key for c in taxonomy]},
            "reasoning": {"type": "string", "maxLength": REASONING_MAX},
        },
        "required": ["key", "reasoning"],
        "additionalProperties": False,
    }
    return {
        "type": "object",
        "properties": {"ranking": {"type": "array", "items": item, "minItems": 3, "maxItems": 3}},
        "required": ["ranking"],
        "additionalProperties": False,
    }


def _literal(s: str) -> str:
    """A GBNF string literal matching ``s`` exactly."""
    return json.dumps(s)


def answer_grammar(taxonomy: list[Cause]) -> str:
    """GBNF grammar accepting exactly the answers :func:`answer_schema` describes (up to the
    distinctness of the keys), with optional single spaces or newlines between tokens."""
    keys = " | ".join(_literal(json.dumps(c.key)) for c in taxonomy)
    return "\n".join([
        'root ::= "{" ws "\\"ranking\\"" ws ":" ws "[" ws item ws "," ws item ws "," ws item ws "]" ws "}"',
        'item ::= "{" ws "\\"key\\"" ws ":" ws key ws "," ws "\\"reasoning\\"" ws ":" ws text ws "}"',
        f"key ::= {keys}",
        'text ::= "\\"" char* "\\""',
        'char ::= [^"\\\\\\x00-\\x1f] | "\\\\" ["\\\\/bfnrt]',
        "ws ::= [ \\n]?",
        "",
    ])  # fmt: skip
