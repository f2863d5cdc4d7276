"""The question rules (when to ask, which answer is in force, the fallbacks), without py_trees.

A fake service holds real QuestionChannels on a ManualClock, so every rule is exact in time.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest
from reasoning_helpers import group_scene, walking_track

from bt_companion.clock import ManualClock
from bt_companion.model import Cell, Group, Scene
from bt_companion.reasoning.asking import AskConfig, AskSchedule, TimedCache, why_no_answer
from bt_companion.reasoning.base import CellAnswer, GroupAnswer
from bt_companion.reasoning.questions import (
    CellQuestion,
    CellTick,
    GroupQuestion,
    GroupQuestionConfig,
    GroupTick,
    walk_yaw,
)
from bt_companion.reasoning.worker import QuestionChannel
from bt_companion.space import build_space


class ScriptedReasoner:
    """Answers what it is told to; counts the calls and records the previous answer it was given."""

    def __init__(self, members: frozenset[int] | None = frozenset({1, 2, 3}), cell: tuple[int, int] | None = None,
                 error: str | None = None) -> None:
        self.members, self.cell, self.error = members, cell, error
        self.group_calls: list[Any] = []
        self.cell_calls: list[Any] = []

    def identify_group(self, scene: Scene, previous: Group | None) -> GroupAnswer:
        self.group_calls.append(previous)
        group = Group(members=self.members, t=scene.t) if self.members is not None and not self.error else None
        return GroupAnswer(group=group, reasoning="", latency_s=0.0, backend="scripted", t=scene.t, error=self.error)

    def select_cell(self, scene: Scene, group: Group, space: Any, previous: Cell | None) -> CellAnswer:
        self.cell_calls.append(previous)
        if self.cell is None or self.error:
            return CellAnswer(cell=None, reasoning="", latency_s=0.0, backend="scripted", t=scene.t,
                              error=self.error or "no cell")
        return CellAnswer(cell=space.cell(*self.cell), reasoning="", latency_s=0.0, backend="scripted", t=scene.t)


class FakeService:
    """What a question needs of a ReasonerService: two channels, the fallback, the source log."""

    def __init__(self, reasoner: ScriptedReasoner, fallback: ScriptedReasoner, clock: ManualClock,
                 max_age_s: float = 2.0, period_s: float = 1.0, distinct: bool = True) -> None:
        common = {"deadline_s": 5.0, "max_age_s": max_age_s, "inline": True}
        self.channels = {
            "group": QuestionChannel(reasoner.identify_group, clock, name="t/group", **common),
            "cell": QuestionChannel(reasoner.select_cell, clock, name="t/cell", **common),
        }
        self.fallback = fallback
        self._period, self._distinct = period_s, distinct
        self.sources: list[tuple[str, str, bool]] = []

    label = "vlm:scripted"

    @property
    def fallback_is_distinct(self) -> bool:
        return self._distinct

    @property
    def default_period_s(self) -> float:
        return self._period

    def note_source(self, question: str, source: str, fallback: bool) -> None:
        self.sources.append((question, source, fallback))


def _at(scene: Scene, t: float, tracks: tuple | None = None) -> Scene:
    robot = dataclasses.replace(scene.robot, t=t)
    return dataclasses.replace(scene, t=t, robot=robot, tracks=scene.tracks if tracks is None else tracks)


# -- the shared pieces ---------------------------------------------------------------------------
def test_schedule_asks_on_the_period_and_after_a_trigger_once_free() -> None:
    s = AskSchedule(period_s=1.0)
    assert s.due(0.0, 5.0, busy=False)  # never asked: ask now
    s.asked(0.0)
    assert not s.due(0.5, 5.0, busy=False)
    assert s.due(1.0, 5.0, busy=False)  # exactly at the period, despite float drift
    s.asked(1.0)
    s.trigger()
    assert not s.due(1.1, 5.0, busy=True)  # remembered while busy...
    assert s.due(1.2, 5.0, busy=False)  # ...and asked as soon as the channel is free
    s.asked(1.2)
    assert not s.due(1.3, 5.0, busy=False)
    default = AskSchedule(period_s=None)
    default.asked(0.0)
    assert not default.due(4.0, 5.0, busy=False) and default.due(5.0, 5.0, busy=False)


def test_timed_cache_refreshes_on_key_period_and_validity() -> None:
    cache: TimedCache[str, int] = TimedCache(period_s=0.5)
    made = iter(range(100))
    assert cache.get("a", 0.0, lambda: next(made)) == 0
    assert cache.get("a", 0.4, lambda: next(made)) == 0  # within the period
    assert cache.get("b", 0.4, lambda: next(made)) == 1  # new key
    assert cache.get("b", 0.9, lambda: next(made)) == 2  # period up
    assert cache.get("b", 1.0, lambda: next(made), valid=lambda v: v != 2) == 3  # no longer valid


def test_ask_config_ranges_come_from_one_declaration() -> None:
    with pytest.raises(ValueError, match=r"AskConfig.fallback_period_s must be >= 0, got -1"):
        AskConfig(fallback_period_s=-1.0)
    with pytest.raises(ValueError, match=r"GroupQuestionConfig.hold_s must be >= 0"):
        GroupQuestionConfig(hold_s=-0.1)


# -- who is the group ----------------------------------------------------------------------------
def _group_setup(reasoner: ScriptedReasoner | None = None, fallback: ScriptedReasoner | None = None,
                 **config: Any) -> tuple[GroupQuestion, FakeService, ManualClock]:
    clock = ManualClock(10.0)
    service = FakeService(reasoner or ScriptedReasoner(), fallback or ScriptedReasoner(frozenset({1, 2})), clock)
    return GroupQuestion(GroupQuestionConfig(**config)), service, clock


def test_fresh_answer_is_used_with_only_its_live_members() -> None:
    q, service, clock = _group_setup(ScriptedReasoner(frozenset({1, 2, 3, 77})))
    choice = q.step(service, GroupTick(group_scene(10.0)), 0, clock.now())
    assert choice.value is not None and choice.value.members == {1, 2, 3}  # 77 is no live track
    assert (choice.source, choice.fallback) == ("vlm:scripted", False)


def test_stale_answer_falls_back_to_geometric_and_says_why() -> None:
    q, service, clock = _group_setup(period_s=100.0)
    q.step(service, GroupTick(group_scene(10.0)), 0, clock.now())
    clock.set(12.5)  # max_age 2 s: the answer about t=10 is stale; the period (100 s) is not up
    choice = q.step(service, GroupTick(_at(group_scene(10.0), 12.5)), 0, clock.now())
    assert choice.value is not None and choice.value.members == {1, 2}  # the fallback's group
    assert choice.source == "geometric (fallback: answer stale)" and choice.fallback


def test_error_answer_reason_reaches_the_source() -> None:
    q, service, clock = _group_setup(ScriptedReasoner(error="malformed: not JSON"))
    choice = q.step(service, GroupTick(group_scene(10.0)), 0, clock.now())
    assert choice.source.startswith("geometric (fallback: ") and choice.fallback
    assert why_no_answer(service.channels["group"]) in choice.source


def test_plain_geometric_profile_is_not_reported_as_a_fallback() -> None:
    clock = ManualClock(10.0)
    service = FakeService(ScriptedReasoner(error="x"), ScriptedReasoner(frozenset({1, 2})), clock, distinct=False)
    choice = GroupQuestion(GroupQuestionConfig()).step(service, GroupTick(group_scene(10.0)), 0, 10.0)
    assert (choice.source, choice.fallback) == ("vlm:scripted", False)


def test_group_is_held_for_hold_s_then_lost() -> None:
    reasoner = ScriptedReasoner()
    fallback = ScriptedReasoner()
    q, service, clock = _group_setup(reasoner, fallback, hold_s=1.5, period_s=100.0)
    q.step(service, GroupTick(group_scene(10.0)), 0, clock.now())
    fallback.members = None  # nobody can name a group any more
    for t, expect in ((11.0, "fresh"), (12.1, "held"), (12.5, "held"), (12.6, "lost")):  # named last at 11.0
        clock.set(t)
        choice = q.step(service, GroupTick(_at(group_scene(10.0), t)), 0, t)
        if expect == "fresh":
            assert choice.value is not None and not choice.fallback
        elif expect == "held":
            assert choice.source == "held (no reasoner names a group)" and choice.value is not None
            assert choice.value.members == {1, 2, 3}
        else:
            assert choice.value is None and choice.source.startswith("group lost")


def test_a_track_appearing_near_the_group_asks_at_once_and_one_far_away_does_not() -> None:
    reasoner = ScriptedReasoner()
    q, service, _ = _group_setup(reasoner, period_s=100.0)
    scene = group_scene(10.0)
    q.step(service, GroupTick(scene), 0, 10.0)
    assert len(reasoner.group_calls) == 1
    far = walking_track(40, 40.0, 30.0, 1.0, 0.0, t=10.1)
    q.step(service, GroupTick(_at(scene, 10.1, (*scene.tracks, far))), 0, 10.1)
    assert len(reasoner.group_calls) == 1
    near = walking_track(41, 10.5, 1.5, 1.1, 0.0, t=10.2)
    q.step(service, GroupTick(_at(scene, 10.2, (*scene.tracks, far, near))), 0, 10.2)
    assert len(reasoner.group_calls) == 2
    # the request carries the group in force as the previous answer
    assert reasoner.group_calls[1] is not None and reasoner.group_calls[1].members == {1, 2, 3}


def test_requery_bump_asks_at_once() -> None:
    reasoner = ScriptedReasoner()
    q, service, _ = _group_setup(reasoner, period_s=100.0)
    q.step(service, GroupTick(group_scene(10.0)), 0, 10.0)
    q.step(service, GroupTick(_at(group_scene(10.0), 10.1)), 0, 10.1)
    assert len(reasoner.group_calls) == 1
    q.step(service, GroupTick(_at(group_scene(10.0), 10.2)), 1, 10.2)
    assert len(reasoner.group_calls) == 2


def test_fallback_is_cached_for_its_period_unless_tracks_change() -> None:
    fallback = ScriptedReasoner(frozenset({1, 2}))
    q, service, _ = _group_setup(ScriptedReasoner(error="down"), fallback, fallback_period_s=0.5,
                                 period_s=100.0)
    scene = group_scene(10.0)
    for i, t in enumerate((10.0, 10.1, 10.2, 10.3)):
        q.step(service, GroupTick(_at(scene, t)), 0, t)
        assert len(fallback.group_calls) == 1, i
    q.step(service, GroupTick(_at(scene, 10.6)), 0, 10.6)
    assert len(fallback.group_calls) == 2
    q.step(service, GroupTick(_at(scene, 10.7, scene.tracks[:4])), 0, 10.7)  # a track vanished
    assert len(fallback.group_calls) == 3


# -- which cell ----------------------------------------------------------------------------------
def _cell_tick(t: float, members: frozenset[int] = frozenset({1, 2, 3})) -> CellTick:
    scene = _at(group_scene(10.0), t)
    group = Group(members=members, t=t)
    return CellTick(scene=scene, group=group, space=build_space(scene, group))


def _safe_cell(space: Any, skip: int = 0) -> tuple[int, int]:
    safe = [(r, c) for r in range(1, space.n_rows + 1) for c in range(1, space.n_cols + 1) if space.is_safe(r, c)]
    return safe[skip]


def test_fresh_cell_is_used_and_an_answer_about_another_group_is_not() -> None:
    clock = ManualClock(10.0)
    tick = _cell_tick(10.0)
    rc = _safe_cell(tick.space)
    fb_rc = _safe_cell(tick.space, skip=1)
    service = FakeService(ScriptedReasoner(cell=rc), ScriptedReasoner(cell=fb_rc), clock, period_s=100.0)
    q = CellQuestion(AskConfig())
    choice = q.step(service, tick, 0, 10.0)
    assert choice.value is not None and (choice.value.row, choice.value.col) == rc and not choice.fallback
    # the group changes: the answer in hand is about the old group; a new question is asked at once
    service.channels["cell"].close()
    service.channels["cell"] = QuestionChannel(ScriptedReasoner(error="down").select_cell, clock, name="x",
                                               deadline_s=5.0, max_age_s=2.0, inline=True)
    moved = _cell_tick(10.1, frozenset({1, 2}))
    first = q.choose(service, moved, 10.1)
    assert first.fallback and (first.value.row, first.value.col) == fb_rc  # type: ignore[union-attr]
    assert first.source == "geometric (fallback: no answer yet)"


def test_unsafe_answer_is_rejected_against_the_live_grid() -> None:
    clock = ManualClock(10.0)
    tick = _cell_tick(10.0)
    unsafe = next((r, c) for r in range(1, tick.space.n_rows + 1) for c in range(1, tick.space.n_cols + 1)
                  if not tick.space.is_safe(r, c))
    service = FakeService(ScriptedReasoner(cell=unsafe), ScriptedReasoner(cell=_safe_cell(tick.space)), clock)
    choice = CellQuestion(AskConfig()).step(service, tick, 0, 10.0)
    assert choice.fallback and choice.value is not None and tick.space.is_safe(choice.value.row, choice.value.col)


def test_no_cell_from_anyone_is_none_so_fixed_cell_takes_over() -> None:
    clock = ManualClock(10.0)
    service = FakeService(ScriptedReasoner(error="down"), ScriptedReasoner(cell=None), clock)
    choice = CellQuestion(AskConfig()).step(service, _cell_tick(10.0), 0, 10.0)
    assert choice.value is None and choice.fallback
    assert choice.source == "none: no cell (fixed cell takes over)"


def test_walk_yaw_faces_the_group_heading_and_none_when_standing() -> None:
    scene = group_scene(10.0)
    yaw = walk_yaw(scene, Group(members=frozenset({1, 2, 3}), t=10.0))
    assert yaw is not None and abs(yaw) < 0.05
    still = dataclasses.replace(scene, tracks=tuple(dataclasses.replace(tr, vx=0.0, vy=0.0) for tr in scene.tracks))
    assert walk_yaw(still, Group(members=frozenset({1, 2}), t=10.0)) is None


# -- answers that outlive their latency (a VLM's, seconds old when they come) --------------------
def test_a_vlm_group_answer_outlives_the_old_five_seconds_while_the_tracks_agree() -> None:
    q, service, clock = _group_setup(period_s=100.0)
    service.channels["group"].max_age_s = 3600.0  # the profile sets no cap: the question's own 30 s rule
    q.step(service, GroupTick(group_scene(10.0)), 0, clock.now())
    for t in (15.0, 25.0, 39.9):
        clock.set(t)
        choice = q.step(service, GroupTick(_at(group_scene(10.0), t)), 0, t)
        assert (choice.source, choice.fallback) == ("vlm:scripted", False), t
    clock.set(40.2)  # 30.2 s after the scene it is about
    choice = q.step(service, GroupTick(_at(group_scene(10.0), 40.2)), 0, 40.2)
    assert choice.source == "geometric (fallback: answer stale)"


def test_a_group_answer_is_dropped_when_the_tracks_say_a_member_left_after_it_was_asked() -> None:
    fallback, vlm = ScriptedReasoner(frozenset({1, 2, 3})), ScriptedReasoner(frozenset({1, 2, 3}))
    q, service, clock = _group_setup(vlm, fallback, period_s=100.0)
    service.channels["group"].max_age_s = 3600.0
    q.step(service, GroupTick(group_scene(10.0)), 0, clock.now())  # asked with the tracks agreeing: 1, 2, 3
    fallback.members = frozenset({1, 2})  # member 3 left, as the tracks now say
    vlm.error = "busy"  # the question asked again gets no usable answer this time
    clock.set(11.0)
    choice = q.step(service, GroupTick(_at(group_scene(10.0), 11.0)), 0, 11.0)
    # the answer about t=10 no longer holds: the fallback's group, and the question was asked again at once
    assert q.contradictions == 1 and service.channels["group"].stats.started == 2
    assert choice.value is not None and choice.value.members == {1, 2}
    assert choice.source == "geometric (fallback: membership changed since: [3] left)"


def test_what_a_group_answer_decided_about_the_scene_it_saw_stands() -> None:
    """The tracks counted 1, 2, 3 when asked; the answer left 3 out; no change since: it stands."""
    fallback = ScriptedReasoner(frozenset({1, 2, 3}))
    q, service, clock = _group_setup(ScriptedReasoner(frozenset({1, 2})), fallback, period_s=100.0,
                                     check_evidence=False)
    service.channels["group"].max_age_s = 3600.0
    for t in (10.0, 12.0, 20.0):
        clock.set(t)
        choice = q.step(service, GroupTick(_at(group_scene(10.0), t)), 0, t)
        assert (choice.source, choice.value.members if choice.value else None) == ("vlm:scripted", {1, 2})


def test_a_cell_answer_that_a_wobble_made_unsafe_moves_to_a_safe_neighbour() -> None:
    from bt_companion.reasoning.questions import nudge_to_safe

    tick = _cell_tick(10.0)
    space = tick.space
    edge = next((r, c) for r in range(1, space.n_rows + 1) for c in range(1, space.n_cols + 1)
                if not space.is_safe(r, c) and any(space.contains(r + dr, c + dc) and space.is_safe(r + dr, c + dc)
                                                    for dr in (-1, 0, 1) for dc in (-1, 0, 1)))
    nudged = nudge_to_safe(*edge, space, tick.scene)
    assert nudged is not None and space.is_safe(*nudged)
    assert max(abs(nudged[0] - edge[0]), abs(nudged[1] - edge[1])) == 1
    blocked = dataclasses.replace(space, unsafe=np.ones_like(space.unsafe))
    assert nudge_to_safe(*edge, blocked, tick.scene) is None


class _RecordingReasoner(ScriptedReasoner):
    """Also keeps the scene and grid each cell question was asked about."""

    def __init__(self, **kw: Any) -> None:
        super().__init__(**kw)
        self.asked: list[tuple[Scene, Any]] = []

    def select_cell(self, scene: Scene, group: Group, space: Any, previous: Cell | None) -> CellAnswer:
        self.asked.append((scene, space))
        return super().select_cell(scene, group, space, previous)


def test_a_cell_question_asks_about_the_scene_its_answer_will_arrive_in() -> None:
    """With a 2 s forecast the request shows everyone 2 s on and the grid built there; 0 asks the live scene."""
    tick = _cell_tick(10.0)
    rc = _safe_cell(tick.space)
    for forecast, ahead in ((2.0, 2.0), (0.0, 0.0)):
        reasoner = _RecordingReasoner(cell=rc)
        service = FakeService(reasoner, ScriptedReasoner(cell=rc), ManualClock(10.0), period_s=100.0)
        CellQuestion(AskConfig(forecast_s=forecast)).step(service, tick, 0, 10.0)
        (scene, space), = reasoner.asked
        assert scene.t == pytest.approx(10.0 + ahead)
        members = [tr for tr in tick.scene.tracks if tr.id in tick.group.members]
        gv = np.mean([tr.velocity for tr in members], axis=0)
        for now, later in zip(tick.scene.tracks, scene.tracks, strict=True):
            v = gv if now.id in tick.group.members else now.velocity  # members keep their formation
            assert (later.x, later.y) == pytest.approx((now.x + v[0] * ahead, now.y + v[1] * ahead))
            assert later.history[-1, 1] == pytest.approx(later.x)  # the trail leads to where they will be
        assert scene.robot.x == pytest.approx(tick.scene.robot.x + tick.scene.robot.vx * ahead)
        shift = np.array(space.origin) - np.array(tick.space.origin)
        assert shift == pytest.approx(np.array(tick.space.velocity) * ahead, abs=1e-9)
        assert (space.n_rows, space.n_cols) == (tick.space.n_rows, tick.space.n_cols)
        assert np.array_equal(scene.obstacles, tick.scene.obstacles)


def test_the_forecast_horizon_is_the_median_of_the_last_latencies_and_none_for_the_geometric_itself() -> None:
    assert AskConfig().forecast_s == 0.0  # off unless a tree asks for it
    tick = _cell_tick(10.0)
    rc = _safe_cell(tick.space)
    q = CellQuestion(AskConfig(forecast_s=None))
    reasoner = _RecordingReasoner(cell=rc)
    service = FakeService(reasoner, ScriptedReasoner(cell=rc), ManualClock(10.0), period_s=100.0)
    assert q.forecast_horizon_s() == 0.0  # nothing known yet: the live scene
    q.delays.extend([9.0, 1.0, 3.0, 2.0, 2.5, 4.0])
    assert q.forecast_horizon_s() == 2.5  # the median of the last five
    q.delays.extend([30.0] * 5)
    assert q.forecast_horizon_s() == 5.0  # capped
    # every answer taken in adds its delay from asking
    q.step(service, tick, 0, 10.0)
    assert q.delays[-1] == pytest.approx(0.0)  # the scripted reasoner answers inline, on the same tick
    plain = FakeService(reasoner, reasoner, ManualClock(10.0), period_s=100.0, distinct=False)
    geometric = CellQuestion(AskConfig(forecast_s=None))
    geometric.delays.extend([2.0] * 5)
    geometric.step(plain, tick, 0, 10.0)
    assert reasoner.asked[-1][0].t == 10.0  # the geometric reasoner answers at once: no forecast
