"""The native gemini backend, through google-genai's http-client option (an httpx2 mock transport)."""

from __future__ import annotations

import base64
import json
import logging

import httpx2
import pytest
from reasoning_helpers import SimpleGrid, group_scene

from bt_companion.errors import ConfigError
from bt_companion.model import Group
from bt_companion.reasoning.gemini_backend import GeminiBackend
from bt_companion.reasoning.prompt_examples import group_example_png
from bt_companion.reasoning.vlm import EXAMPLE_CAPTION, REAL_CAPTION, VlmReasoner

KEY = "AIza-test-key-0123456789"


class Mock:
    """Answers generateContent like the Gemini API; records every request it sees."""

    def __init__(self) -> None:
        self.mode = "good"
        self.text = ""
        self.requests: list[httpx2.Request] = []

    def __call__(self, request: httpx2.Request) -> httpx2.Response:
        self.requests.append(request)
        if self.mode == "fail":
            return httpx2.Response(503, json={"error": {"code": 503, "message": "overloaded", "status": "UNAVAILABLE"}})
        if self.mode == "timeout":
            raise httpx2.ReadTimeout("timed out", request=request)
        return httpx2.Response(200, json={
            "candidates": [{"content": {"role": "model", "parts": [{"text": self.text}]}, "finishReason": "STOP"}],
            "modelVersion": "gemini-test",
        })


@pytest.fixture
def mock():
    return Mock()


@pytest.fixture
def reasoner(mock, monkeypatch):
    monkeypatch.setenv("TEST_GEMINI_KEY", KEY)
    client = httpx2.Client(transport=httpx2.MockTransport(mock))
    backend = GeminiBackend(model="gemini-2.5-flash-lite", api_key_env="TEST_GEMINI_KEY", timeout_s=1.0,
                            http_client=client)
    return VlmReasoner(backend, image_px=256)


def test_group_answer_and_request(mock, reasoner):
    mock.text = json.dumps({"reasoning": "1 and 2 walk with the robot", "members": [1, 2]})
    answer = reasoner.identify_group(group_scene(), previous=None)
    assert answer.ok, answer.error
    assert answer.group.members == frozenset({1, 2})
    assert answer.backend.endswith("gemini:gemini-2.5-flash-lite")
    req = mock.requests[-1]
    assert "gemini-2.5-flash-lite:generateContent" in str(req.url)
    assert req.headers["x-goog-api-key"] == KEY
    body = json.loads(req.content)
    parts = [p for c in body["contents"] for p in c["parts"]]
    # caption, example picture, caption, real picture, then the prompt
    kinds = ["image" if "inlineData" in p else p.get("text", "")[:14] for p in parts]
    assert kinds[:4] == [EXAMPLE_CAPTION[:14], "image", REAL_CAPTION[:14], "image"], kinds
    pngs = []
    for image in (p["inlineData"] for p in parts if "inlineData" in p):
        assert image.get("mimeType", image.get("mime_type")) == "image/png"
        data = image["data"]  # the SDK sends URL-safe base64 without padding
        pngs.append(base64.urlsafe_b64decode(data + "=" * (-len(data) % 4)))
        assert pngs[-1][:4] == b"\x89PNG"
    assert len(pngs) == 2 and pngs[0] == group_example_png(256, reasoner.trail_s) and pngs[0] != pngs[1]
    assert any("Previous group: none" in p.get("text", "") for p in parts)
    config = body["generationConfig"]
    assert config["responseMimeType"] == "application/json"
    assert list(config["responseJsonSchema"]["properties"]) == ["reasoning", "members"]
    assert "social-reasoning module" in body["systemInstruction"]["parts"][0]["text"]


def test_cell_answer(mock, reasoner):
    mock.text = json.dumps({"reasoning": "free side", "row": 1, "col": 4})
    answer = reasoner.select_cell(group_scene(), Group(frozenset({1, 2, 3}), 10.0), SimpleGrid(), None)
    assert answer.ok and (answer.cell.row, answer.cell.col) == (1, 4)


def test_malformed_rejected(mock, reasoner):
    mock.text = "```json\n{\"reasoning\": \"x\", \"members\": [4]}\n```"
    answer = reasoner.identify_group(group_scene(), previous=None)
    assert answer.error.startswith("unknown_id")
    assert reasoner.rejections.counts == {"unknown_id": 1}


def test_failure_tried_once(mock, reasoner, caplog):
    mock.mode = "fail"
    with caplog.at_level(logging.DEBUG):
        answer = reasoner.identify_group(group_scene(), previous=None)
    assert answer.error.startswith("transport")
    assert len(mock.requests) == 1  # HttpRetryOptions(attempts=1): the SDK's 5 attempts are off
    assert KEY not in caplog.text and KEY not in answer.error and KEY not in repr(reasoner.backend)


def test_timeout_is_a_transport_error(mock, reasoner):
    mock.mode = "timeout"
    answer = reasoner.identify_group(group_scene(), previous=None)
    assert answer.error.startswith("transport")
    assert len(mock.requests) == 1


def test_missing_key(monkeypatch):
    monkeypatch.delenv("NO_SUCH_GEMINI_KEY", raising=False)
    with pytest.raises(ConfigError, match="NO_SUCH_GEMINI_KEY"):
        GeminiBackend(model="m", api_key_env="NO_SUCH_GEMINI_KEY")
