"""A group answer held against the tracks: named strangers left out, dropped walkers kept."""

from __future__ import annotations

import dataclasses

import pytest
from reasoning_helpers import group_scene, walking_track
from test_reasoning_questions import FakeService, ScriptedReasoner

from bt_companion.clock import ManualClock
from bt_companion.model import Group
from bt_companion.reasoning.evidence import EvidenceConfig, settle_group_answer, walk_together
from bt_companion.reasoning.questions import GroupQuestion, GroupQuestionConfig, GroupTick

CFG = EvidenceConfig()
MEMBERS = frozenset({1, 2, 3})  # group_scene: 1, 2, 3 walk +x together; 9 walks -x; 12 crosses


def test_walk_together_needs_closeness_and_alike_motion() -> None:
    a = walking_track(1, 0.0, 0.0, 1.1, 0.0)
    assert walk_together(a, walking_track(2, 0.0, 1.0, 1.2, 0.1), CFG)
    assert not walk_together(a, walking_track(3, 0.0, 1.0, -1.0, 0.0), CFG)  # close, opposite way
    assert not walk_together(a, walking_track(4, 0.0, 4.0, 1.1, 0.0), CFG)  # alike, too far
    s1, s2 = walking_track(5, 0.0, 0.0, 0.05, 0.0), walking_track(6, 1.0, 0.0, 0.0, 0.1)
    assert walk_together(s1, s2, CFG)  # two people standing together


def test_a_named_passer_by_is_left_out() -> None:
    scene = group_scene()
    settled = settle_group_answer(scene, frozenset({1, 2, 9}), Group(MEMBERS, t=9.0), CFG)
    assert settled.left_out == {9} and settled.members == {1, 2, 3}  # 3 dropped but in step: kept
    assert settled.kept == {3} and settled.disagrees


def test_a_member_who_walks_away_may_be_dropped() -> None:
    scene = group_scene()
    away = walking_track(3, 9.5, -2.0, 0.2, -1.2)  # member 3 turns off
    tracks = tuple(away if tr.id == 3 else tr for tr in scene.tracks)
    settled = settle_group_answer(dataclasses.replace(scene, tracks=tracks), frozenset({1, 2}),
                                  Group(MEMBERS, t=9.0), CFG)
    assert settled.members == {1, 2} and not settled.disagrees


def test_a_newcomer_walking_in_step_is_accepted() -> None:
    scene = group_scene()
    newcomer = walking_track(4, 10.6, 1.5, 1.1, 0.0)
    settled = settle_group_answer(dataclasses.replace(scene, tracks=(*scene.tracks, newcomer)),
                                  frozenset({1, 2, 3, 4}), Group(MEMBERS, t=9.0), CFG)
    assert settled.members == {1, 2, 3, 4} and not settled.disagrees


def test_without_a_previous_group_the_answer_stands() -> None:
    settled = settle_group_answer(group_scene(), frozenset({9, 12}), None, CFG)
    assert settled.members == {9, 12} and not settled.disagrees


def test_the_question_does_not_follow_a_stranger_named_by_the_reasoner() -> None:
    clock = ManualClock(10.0)
    reasoner = ScriptedReasoner(MEMBERS)
    service = FakeService(reasoner, ScriptedReasoner(MEMBERS), clock, period_s=0.5)
    q = GroupQuestion(GroupQuestionConfig())
    scene = group_scene(10.0)
    assert q.step(service, GroupTick(scene), 0, 10.0).value.members == MEMBERS  # type: ignore[union-attr]
    reasoner.members = frozenset({1, 2, 3, 9})  # a well-formed answer naming the passer-by
    clock.set(10.5)
    later = dataclasses.replace(scene, t=10.5, robot=dataclasses.replace(scene.robot, t=10.5))
    choice = q.step(service, GroupTick(later), 0, 10.5)
    assert choice.value is not None and choice.value.members == MEMBERS
    assert q.disagreements == 1 and "left out [9]" in q.last_disagreement


def test_the_check_can_be_switched_off() -> None:
    clock = ManualClock(10.0)
    service = FakeService(ScriptedReasoner(frozenset({1, 2, 3, 9})), ScriptedReasoner(MEMBERS), clock)
    q = GroupQuestion(GroupQuestionConfig(check_evidence=False))
    q.previous = Group(MEMBERS, t=9.0)
    choice = q.step(service, GroupTick(group_scene(10.0)), 0, 10.0)
    assert choice.value is not None and 9 in choice.value.members


@pytest.mark.parametrize("field", ["together_m", "speed_diff_mps"])
def test_evidence_ranges(field: str) -> None:
    with pytest.raises(ValueError, match=rf"EvidenceConfig\.{field} must be > 0"):
        EvidenceConfig(**{field: 0.0})
