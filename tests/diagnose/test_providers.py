"""Providers against a local stub server on 127.0.0.1; keys never leak; failures fall back."""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, HTTPServer

import pytest

from rapt.diagnose import ProviderError, diagnose, diagnose_async, make_provider

SECRET = "sk-test-do-not-log-123"


class _Stub(BaseHTTPRequestHandler):
    answer = ""
    status = 200
    delay = 0.0
    seen: list = []

    def do_POST(self):  # noqa: N802 - http.server API
        body = json.loads(self.rfile.read(int(self.headers["content-length"])))
        _Stub.seen.append((self.path, self.headers, body))
        time.sleep(_Stub.delay)
        if self.path.endswith("/chat/completions"):
            payload = {"choices": [{"message": {"content": _Stub.answer}}]}
        else:
            payload = {"content": [{"type": "text", "text": _Stub.answer}]}
        data = json.dumps(payload).encode()
        self.send_response(_Stub.status)
        self.send_header("content-type", "application/json")
        self.send_header("content-length", str(len(data)))
        self.end_headers()
        self.wfile.write(data)

    def log_message(self, *args):
        pass


@pytest.fixture
def stub():
    server = HTTPServer(("127.0.0.1", 0), _Stub)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    _Stub.answer, _Stub.status, _Stub.delay, _Stub.seen = "", 200, 0.0, []
    yield f"http://127.0.0.1:{server.server_port}"
    server.shutdown()
    server.server_close()


EVIDENCE = {
    "schema": "rapt.evidence/1", "episode": {"index": 0},
    "detection": {"step": 300, "time_s": 6.0, "time_from_start_s": 6.0, "peak_risk": 3.0,
                  "persistence": 0.1, "gates": {"local": [{"name": "q_left_knee", "risk": 3.0}],
                                                "global": False, "global_risk": 0.4, "range": []}},
    "saliency": {"group_shares": {"legs": 0.9, "other": 0.1}, "onset_step": 295,
                 "top_dimensions": []},
    "concentration": 0.8,
    "signatures": [{"name": "q_left_knee", "group": "legs", "kind": "position", "frozen": 0.0,
                    "jump": 12.0, "amplitude_ratio": 1.0, "roughness_ratio": 1.0,
                    "saturation": 0.0}],
    "commands": None, "context": {}, "figures": {},
    "ground_truth": {"fault": "sensor_bias", "onset": 295, "label": 1},
}


def test_openai_compatible_round_trip(stub, monkeypatch, tmp_path):
    """The chat endpoint gets the prompt, image and bearer key; the ranking is parsed."""
    monkeypatch.setenv("MY_KEY", SECRET)
    img = tmp_path / "h.png"
    img.write_bytes(b"\x89PNG fake")
    _Stub.answer = '```json\n{"ranking": [{"id": 5, "reasoning": "step"}, {"id": 7}, {"id": 6}]}\n```'
    prov = make_provider("openai", model="m", base_url=f"{stub}/v1", api_key_env="MY_KEY")
    res = diagnose(EVIDENCE, prov, images=[img])
    assert [r["id"] for r in res["ranking"]] == [5, 7, 6] and res["provider"] == "openai"
    path, headers, body = _Stub.seen[0]
    assert path == "/v1/chat/completions" and headers["authorization"] == f"Bearer {SECRET}"
    parts = body["messages"][0]["content"]
    assert parts[1]["image_url"]["url"].startswith("data:image/png;base64,")
    assert "sensor_bias\"" not in parts[0]["text"]  # no ground truth in the prompt


def test_anthropic_round_trip(stub, monkeypatch):
    """The Messages endpoint gets x-api-key and the answer's text blocks are parsed."""
    monkeypatch.setenv("ANTHROPIC_API_KEY", SECRET)
    _Stub.answer = "1. 12 - weak joint\n2. 13\n3. 14"
    res = diagnose(EVIDENCE, make_provider("anthropic", model="claude", base_url=stub))
    assert [r["id"] for r in res["ranking"]] == [12, 13, 14]
    assert _Stub.seen[0][0] == "/v1/messages" and _Stub.seen[0][1]["x-api-key"] == SECRET


def test_http_error_never_shows_key_and_falls_back(stub, monkeypatch):
    """An HTTP 500 is reported without the key and the classifier's ranking is used."""
    monkeypatch.setenv("MY_KEY", SECRET)
    _Stub.status = 500
    prov = make_provider("openai", model="m", base_url=stub, api_key_env="MY_KEY")
    with pytest.raises(ProviderError) as exc:
        prov.complete("x", [])
    assert SECRET not in str(exc.value) and "HTTP 500" in str(exc.value)
    res = diagnose(EVIDENCE, prov)
    assert res["fallback"] == res["classifier"] and len(res["ranking"]) == 3
    assert SECRET not in json.dumps(res)


def test_timeout_is_enforced_off_the_caller_thread(stub):
    """A slow server trips the timeout; diagnose_async returns a future at once."""
    _Stub.delay, _Stub.answer = 4.0, '{"ranking": [{"id": 1}]}'
    prov = make_provider("openai", model="m", base_url=stub, timeout=1.5)
    t0 = time.monotonic()
    fut = diagnose_async(EVIDENCE, prov)
    # well before the timeout, so a call that blocked the caller fails even on a busy machine
    assert time.monotonic() - t0 < 1.0
    res = fut.result(timeout=10)
    assert res["fallback"] == res["classifier"] and "timeout" in res["notes"][0]


def test_none_provider_writes_prompt_and_images(tmp_path):
    """`none` writes the prompt and images for another tool, and offline ranks meanwhile."""
    img = tmp_path / "k.png"
    img.write_bytes(b"png")
    res = diagnose(EVIDENCE, make_provider("none", out_dir=tmp_path / "out"), images=[img])
    assert (tmp_path / "out" / "prompt" / "prompt.txt").read_text().count("Root-cause classes") == 1
    assert (tmp_path / "out" / "prompt" / "k.png").exists() and len(res["ranking"]) == 3


def test_unknown_provider_lists_choices():
    """A typo names the valid providers."""
    with pytest.raises(ValueError, match="known: offline, none, openai"):
        make_provider("opnai")
