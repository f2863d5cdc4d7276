"""The openai backend against a loopback OpenAI-compatible server: good, fenced, malformed, slow, failing."""

from __future__ import annotations

import base64
import json
import logging
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
from reasoning_helpers import SimpleGrid, group_scene

from bt_companion.errors import ConfigError
from bt_companion.model import Cell, Group
from bt_companion.reasoning.openai_backend import OpenAIBackend
from bt_companion.reasoning.prompt_examples import cell_example_png, group_example_png
from bt_companion.reasoning.prompts import load_prompt
from bt_companion.reasoning.vlm import EXAMPLE_CAPTION, REAL_CAPTION, VlmReasoner, VlmRequest

KEY = "sk-test-0123456789abcdef"


class FakeServer:
    """A chat-completions endpoint on 127.0.0.1 whose answer the test sets per request."""

    def __init__(self) -> None:
        self.mode = "good"
        self.content = ""
        self.requests: list[dict] = []
        self.headers: list[dict] = []
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args) -> None:  # keep test output quiet
                pass

            def do_POST(self) -> None:
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                server.requests.append(body)
                server.headers.append({k.lower(): v for k, v in self.headers.items()})
                if server.mode == "fail":
                    self._send(500, {"error": {"message": "internal error", "type": "server_error"}})
                    return
                if server.mode == "unauthorized":
                    echoed = self.headers.get("authorization")
                    self._send(401, {"error": {"message": f"Incorrect API key provided: {echoed}"}})
                    return
                if server.mode == "slow":
                    time.sleep(1.5)
                if server.mode == "garbage":
                    raw = b"<html>not json</html>"
                    self.send_response(200)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(raw)))
                    self.end_headers()
                    self.wfile.write(raw)
                    return
                self._send(200, {
                    "id": "chatcmpl-1", "object": "chat.completion", "created": 0, "model": body["model"],
                    "choices": [{"index": 0, "finish_reason": "stop",
                                 "message": {"role": "assistant", "content": server.content}}],
                    "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2},
                })

            def _send(self, code: int, payload: dict) -> None:
                raw = json.dumps(payload).encode()
                try:
                    self.send_response(code)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(raw)))
                    self.end_headers()
                    self.wfile.write(raw)
                except (BrokenPipeError, ConnectionResetError):  # the client gave up (timeout test)
                    pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
        self.thread.start()
        self.base_url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def server():
    s = FakeServer()
    yield s
    s.close()


@pytest.fixture
def reasoner_for(server, monkeypatch):
    monkeypatch.setenv("TEST_VLM_KEY", KEY)

    def make(**kw) -> VlmReasoner:
        opts = {"base_url": server.base_url, "model": "test-vlm", "api_key_env": "TEST_VLM_KEY", "timeout_s": 2.0}
        opts.update(kw)
        return VlmReasoner(OpenAIBackend(**opts), image_px=256)

    return make


def test_good_group_answer_and_request_shape(server, reasoner_for):
    server.content = json.dumps({"reasoning": "1, 2 and 3 walk with the robot", "members": [1, 2, 3]})
    reasoner = reasoner_for()
    scene = group_scene()
    answer = reasoner.identify_group(scene, previous=Group(frozenset({1, 2}), 9.0))
    assert answer.ok, answer.error
    assert answer.group.members == frozenset({1, 2, 3})
    assert answer.t == scene.t and answer.prompt_version == load_prompt("identify_group").version_tag
    assert answer.reasoning.startswith("1, 2 and 3")
    assert answer.backend.endswith("openai:test-vlm")

    body = server.requests[-1]
    assert body["model"] == "test-vlm"
    system, user = body["messages"]
    assert system["role"] == "system"
    # the prompt, then the example's picture and the real one, each after a caption saying which
    text, ex_caption, ex_image, real_caption, real_image = user["content"]
    assert [p["type"] for p in user["content"]] == ["text", "text", "image_url", "text", "image_url"]
    assert "1, 2, 3, 9, 12" in text["text"] and "Previous group: 1, 2." in text["text"]
    assert "FIRST image" in text["text"] and "SECOND image" in text["text"]
    assert ex_caption["text"] == EXAMPLE_CAPTION and real_caption["text"] == REAL_CAPTION
    pngs = []
    for image in (ex_image, real_image):
        url = image["image_url"]["url"]
        assert url.startswith("data:image/png;base64,")
        pngs.append(base64.b64decode(url.split(",", 1)[1]))
        assert pngs[-1][:8] == b"\x89PNG\r\n\x1a\n"
    assert pngs[0] == group_example_png(256, reasoner.trail_s)  # the cached example picture, at the same size
    assert pngs[0] != pngs[1]
    fmt = body["response_format"]
    assert fmt["type"] == "json_schema"
    assert list(fmt["json_schema"]["schema"]["properties"]) == ["reasoning", "members"]
    assert fmt["json_schema"]["schema"]["properties"]["members"]["items"]["enum"] == [1, 2, 3, 9, 12]
    assert server.headers[-1]["authorization"] == f"Bearer {KEY}"


def test_good_cell_answer_fenced(server, reasoner_for):
    server.content = 'Here is my answer:\n```json\n{"reasoning": "beside the group", "row": 2, "col": 5}\n```'
    grid = SimpleGrid()
    answer = reasoner_for().select_cell(group_scene(), Group(frozenset({1, 2, 3}), 10.0), grid,
                                        previous=Cell(2, 4, 0.0, 0.0))
    assert answer.ok, answer.error
    assert (answer.cell.row, answer.cell.col) == (2, 5)
    assert answer.cell.position.tolist() == grid.cell(2, 5).position.tolist()
    schema = server.requests[-1]["response_format"]["json_schema"]["schema"]
    assert list(schema["properties"]) == ["reasoning", "row", "col"]
    assert schema["properties"]["row"]["maximum"] == grid.n_rows
    content = server.requests[-1]["messages"][1]["content"]
    assert "row 2, column 4" in content[0]["text"]
    images = [base64.b64decode(p["image_url"]["url"].split(",", 1)[1]) for p in content if p["type"] == "image_url"]
    assert len(images) == 2 and images[0] == cell_example_png(4.0) and images[0] != images[1]


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        ("I think 1 and 2 are the group.", "not_json"),
        ('{"members": [1, 2]}', "missing_field"),
        ('{"reasoning": "x", "members": [1, 77]}', "unknown_id"),
        ('{"reasoning": "x", "members": ["1"]}', "bad_type"),
        ("", "empty"),
    ],
)
def test_malformed_answers_are_rejected_and_counted(server, reasoner_for, content, reason):
    server.content = content
    reasoner = reasoner_for()
    answer = reasoner.identify_group(group_scene(), previous=None)
    assert not answer.ok and answer.group is None
    assert answer.error.startswith(reason)
    assert reasoner.rejections.counts == {reason: 1}


def test_unsafe_and_out_of_grid_cells_rejected(server, reasoner_for):
    reasoner = reasoner_for()
    grid = SimpleGrid(unsafe={(3, 3)})
    group = Group(frozenset({1, 2, 3}), 10.0)
    server.content = json.dumps({"reasoning": "x", "row": 3, "col": 3})
    assert reasoner.select_cell(group_scene(), group, grid, None).error.startswith("unsafe_cell")
    server.content = json.dumps({"reasoning": "x", "row": 9, "col": 1})
    assert reasoner.select_cell(group_scene(), group, grid, None).error.startswith("out_of_grid")
    assert reasoner.rejections.counts == {"unsafe_cell": 1, "out_of_grid": 1}


def test_slow_server_times_out_quickly(server, reasoner_for):
    server.mode = "slow"
    reasoner = reasoner_for(timeout_s=0.3, max_retries=0)
    t0 = time.monotonic()
    answer = reasoner.identify_group(group_scene(), previous=None)
    elapsed = time.monotonic() - t0
    assert answer.error.startswith("transport") and "Timeout" in answer.error
    assert elapsed < 1.2, f"the request took {elapsed:.2f} s despite a 0.3 s timeout"
    assert len(server.requests) == 1


def test_failing_server_retried_at_most_once(server, reasoner_for):
    server.mode = "fail"
    answer = reasoner_for(max_retries=1).identify_group(group_scene(), previous=None)
    assert answer.error.startswith("transport")
    assert len(server.requests) == 2  # one try + one retry, not the SDK's default two retries


def test_garbage_http_body_is_a_transport_error(server, reasoner_for):
    server.mode = "garbage"
    answer = reasoner_for(max_retries=0).identify_group(group_scene(), previous=None)
    assert not answer.ok and answer.group is None
    assert answer.error.startswith("transport")


def test_key_never_logged_or_in_errors(server, reasoner_for, caplog):
    server.mode = "unauthorized"
    reasoner = reasoner_for(max_retries=0)
    with caplog.at_level(logging.DEBUG):
        answer = reasoner.identify_group(group_scene(), previous=None)
    assert answer.error.startswith("transport")
    assert KEY not in answer.error
    assert KEY not in caplog.text
    assert KEY not in repr(reasoner.backend)


def test_missing_key_env_is_a_config_error(monkeypatch):
    monkeypatch.delenv("NO_SUCH_KEY_VAR", raising=False)
    with pytest.raises(ConfigError, match="NO_SUCH_KEY_VAR"):
        OpenAIBackend(base_url="http://127.0.0.1:9/v1", model="m", api_key_env="NO_SUCH_KEY_VAR")
    with pytest.raises(ConfigError, match="max_retries"):
        OpenAIBackend(base_url="http://127.0.0.1:9/v1", model="m", max_retries=2)


def test_local_server_without_key(server, monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", "sk-must-not-be-used")
    server.content = json.dumps({"reasoning": "r", "members": [1]})
    reasoner = VlmReasoner(OpenAIBackend(base_url=server.base_url, model="local", response_format="json_object"),
                           image_px=256)
    assert reasoner.identify_group(group_scene(), None).ok
    assert server.headers[-1]["authorization"] == "Bearer EMPTY"
    assert server.requests[-1]["response_format"] == {"type": "json_object"}


def test_skill_with_openai_profile_from_config(server, monkeypatch, tmp_path):
    """Config profile -> OpenAIBackend -> worker thread -> IdentifyGroup, against the loopback server."""
    import py_trees

    from bt_companion.tree.clock import ManualClock
    from bt_companion.tree.context import Context
    from bt_companion.tree.loader import load_tree
    from bt_companion.tree.runtime import Runtime

    monkeypatch.setenv("TEST_VLM_KEY", KEY)
    # the tracks agree with the answer (1, 2 and 3 walk together): it steers as given
    server.content = json.dumps({"reasoning": "1, 2 and 3 walk with the robot", "members": [1, 2, 3]})
    tree = tmp_path / "t.yaml"
    tree.write_text(
        "format: bt_companion/1\nmain: T\ntrees:\n  T:\n    root:\n      type: IdentifyGroup\n"
        "      params: {reasoner: vlm}\n"
        '      in: {tracks: "{tracks}", robot: "{robot}"}\n'
        '      out: {group: "{group}", source: "{source}", stats: "{reasoner_stats}"}\n'
    )
    config = {"reasoners": {"vlm": {"backend": "openai", "base_url": server.base_url, "model": "test-vlm",
                                    "api_key_env": "TEST_VLM_KEY", "timeout_s": 2.0, "image_px": 256}}}
    clock = ManualClock(10.0)
    rt = Runtime(tree=load_tree(tree), context=Context(io=None, clock=clock, config=config))
    rt.setup()
    bb = py_trees.blackboard.Blackboard
    scene = group_scene()
    try:
        bb.set("/tracks", scene.tracks)
        bb.set("/robot", scene.robot)
        rt.tick_once()
        assert bb.get("/source").startswith("geometric (fallback")
        deadline = time.monotonic() + 5.0
        while bb.get("/source") != "vlm:openai":
            assert time.monotonic() < deadline, bb.get("/source")
            time.sleep(0.02)
            rt.tick_once()
        assert bb.get("/group").members == frozenset({1, 2, 3})
        assert bb.get("/reasoner_stats")["calls"] == 1
        assert len(server.requests) == 1
    finally:
        rt.shutdown()


def test_single_picture_request_sends_one_image_without_captions():
    """A request without an example picture is sent as before: the text, then one image."""
    backend = OpenAIBackend(base_url="http://127.0.0.1:9/v1", model="m")
    png = b"\x89PNG\r\n\x1a\nfake"
    user = backend.build_messages(VlmRequest("s", "u", png, "n", {}))[1]
    assert [p["type"] for p in user["content"]] == ["text", "image_url"]
    backend.close()


def test_client_that_sees_no_images_gets_neither_picture(server, reasoner_for):
    """``sees_images = False`` (the simulated VLM): no real picture and no example picture."""
    seen: list[VlmRequest] = []

    class Blind:
        name = "blind"
        sees_images = False

        def complete(self, request: VlmRequest) -> str:
            seen.append(request)
            return json.dumps({"reasoning": "r", "members": [1]})

    reasoner = VlmReasoner(Blind(), image_px=256)
    assert reasoner.identify_group(group_scene(), None).ok
    seen_cell = reasoner.select_cell(group_scene(), Group(frozenset({1, 2, 3}), 10.0), SimpleGrid(), None)
    assert seen_cell.error  # the blind client answered a group: rejected, but the request was made
    for request in seen:
        assert request.image_png == b"" and request.example_png == b"" and request.images() == []
        assert "FIRST image" not in request.user
