"""The decision log: JSONL lines a person can read, written by the reasoner questions."""

from __future__ import annotations

import json
import math

import pytest
from reasoning_helpers import group_scene
from test_reasoning_questions import FakeService, ScriptedReasoner

from bt_companion.clock import ManualClock
from bt_companion.decisions import DecisionLog, NullDecisionLog, read_decisions
from bt_companion.reasoning.questions import GroupQuestion, GroupQuestionConfig, GroupTick


def test_lines_are_json_with_t_and_kind_and_plain_values(tmp_path) -> None:
    path = tmp_path / "d" / "decisions.jsonl"
    log = DecisionLog(path)
    log.record(1.5, "ask", question="group", ids=frozenset({3, 1}), latency_s=math.nan)
    log.record(2.0, "stop", reason="no safe command")
    log.close()
    lines = path.read_text().splitlines()
    assert json.loads(lines[0]) == {"t": 1.5, "kind": "ask", "question": "group", "ids": [1, 3], "latency_s": None}
    assert [e["kind"] for e in read_decisions(path)] == ["ask", "stop"]
    with pytest.raises(ValueError, match="unknown decision kind 'guess'"):
        log.record(0.0, "guess")


def test_a_bad_line_is_named(tmp_path) -> None:
    path = tmp_path / "bad.jsonl"
    path.write_text('{"t": 0, "kind": "ask"}\n{"t": 1}\n')
    with pytest.raises(ValueError, match=r"bad\.jsonl:2: a decision needs 't' and a 'kind'"):
        read_decisions(path)
    path.write_text("not json\n")
    with pytest.raises(ValueError, match=r"bad\.jsonl:1: not a JSON object"):
        read_decisions(path)


def test_null_log_keeps_nothing() -> None:
    log = NullDecisionLog()
    log.record(0.0, "ask")
    assert log.entries == [] and log.count("ask") == 0


def test_questions_log_ask_answer_reject_and_fallback_transitions() -> None:
    clock = ManualClock(10.0)
    reasoner = ScriptedReasoner(error="malformed: not JSON")
    service = FakeService(reasoner, ScriptedReasoner(frozenset({1, 2, 3})), clock, period_s=0.5)
    q = GroupQuestion(GroupQuestionConfig())
    q.decisions, q.profile = DecisionLog(None), "vlm"
    scene = group_scene(10.0)
    q.step(service, GroupTick(scene), 0, 10.0)  # the answer is refused: the fallback engages
    reasoner.error = None
    clock.set(10.5)
    q.step(service, GroupTick(scene), 0, 10.5)  # a good answer: the fallback is released
    kinds = [(e["kind"], e.get("question")) for e in q.decisions.entries]
    assert kinds == [("ask", "group"), ("reject", "group"), ("fallback_on", "group"),
                     ("ask", "group"), ("answer", "group"), ("fallback_off", "group")]
    reject, answer = q.decisions.entries[1], q.decisions.entries[4]
    assert reject["reason"] == "malformed: not JSON" and reject["t"] == 10.0
    assert answer["members"] == [1, 2, 3] and answer["backend"] == "scripted" and answer["t"] == 10.5
    assert q.decisions.entries[2]["source"].startswith("geometric (fallback: malformed")
