"""IdentifyGroup, CheckMembershipChange and SelectCell in loaded trees, on a manual clock.

The VLM is a stand-in reasoner injected into the run's shared ReasonerService, so a test can
make it slow (3 s), failing or right on cue; the fallback is the real geometric reasoner and
the space the real InteractionSpace.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import py_trees
import pytest
from py_trees.common import Status
from reasoning_helpers import walking_track

from bt_companion.model import Cell, Group, RobotState, Scene
from bt_companion.reasoning.base import CellAnswer, GroupAnswer
from bt_companion.reasoning.profiles import ReasonerProfile
from bt_companion.reasoning.questions import live_slot as _live_slot
from bt_companion.reasoning.service import ReasonerService
from bt_companion.space import build_space
from bt_companion.tree.clock import ManualClock
from bt_companion.tree.context import Context
from bt_companion.tree.loader import load_tree
from bt_companion.tree.runtime import Runtime

GROUP_TREE = """
format: bt_companion/1
main: T
trees:
  T:
    root:
      type: Sequence
      memory: false
      children:
        - type: IdentifyGroup
          params: {reasoner: vlm}
          in: {tracks: "{tracks}", robot: "{robot}", obstacles: "{obstacles}", requery: "{requery}"}
          out: {group: "{group}", source: "{group_source}", stats: "{reasoner_stats}", scene: "{scene}"}
        - type: CheckMembershipChange
          params: {confirm_s: 0.5}
          in: {group: "{group}"}
          out: {events: "{events}", requery: "{requery}", change: "{change}"}
"""

CELL_TREE = """
format: bt_companion/1
main: T
trees:
  T:
    root:
      type: SelectCell
      params: {reasoner: vlm}
      in: {space: "{space}", group: "{group}", tracks: "{tracks}", robot: "{robot}", obstacles: "{obstacles}",
           requery: "{requery}"}
      out: {goal: "{goal}", cell: "{cell}", source: "{cell_source}", stats: "{reasoner_stats}"}
"""


def scene_at(t: float, leaver_turns_at: float | None = None) -> Scene:
    """Members 1, 2, 3 walk +x at 1.1 m/s beside the robot; person 9 walks the other way."""
    x = 1.1 * t
    tracks = [walking_track(1, x, 0.0, 1.1, 0.0, t), walking_track(2, x + 0.2, 0.8, 1.1, 0.0, t)]
    if leaver_turns_at is None or t < leaver_turns_at:
        tracks.append(walking_track(3, x - 0.5, 0.4, 1.1, 0.0, t))
    else:  # member 3 turns left and walks away
        dt = t - leaver_turns_at
        x3, y3 = 1.1 * leaver_turns_at - 0.5, 0.4 + 1.3 * dt
        ts = np.arange(t - 4.0, t + 1e-9, 0.2)
        hist = np.column_stack([ts, np.where(ts < leaver_turns_at, 1.1 * ts - 0.5, x3),
                                0.4 + 1.3 * np.clip(ts - leaver_turns_at, 0, None)])
        from bt_companion.model import Track

        tracks.append(Track(id=3, t=t, x=x3, y=y3, vx=0.0, vy=1.3, history=hist))
    tracks.append(walking_track(9, 30.0 - 1.0 * t, 5.0, -1.0, 0.0, t))
    robot = RobotState(t=t, x=x, y=-1.2, yaw=0.0, vx=1.1)
    return Scene(t=t, robot=robot, tracks=tuple(tracks), obstacles=np.zeros((0, 2)))


def publish(scene: Scene, space_group: frozenset[int] | None = None) -> None:
    bb = py_trees.blackboard.Blackboard
    bb.set("/tracks", scene.tracks)
    bb.set("/robot", scene.robot)
    bb.set("/obstacles", scene.obstacles)
    if space_group is not None:
        bb.set("/group", Group(space_group, scene.t))
        bb.set("/space", build_space(scene, space_group))


def get(key: str):
    return py_trees.blackboard.Blackboard.storage.get(key)


class StandInVlm:
    """A reasoner whose answers, delay and failures the test controls."""

    name = "stand-in"

    def __init__(self) -> None:
        self.mode = "slow"            # slow | fail | raise | ok
        self.members = frozenset({1, 2})
        self.cell = (1, 5)
        self.release = threading.Event()
        self.calls = 0

    def _wait(self) -> None:
        if self.mode == "slow":
            self.release.wait(3.0)  # a 3 s VLM, unless the test lets it answer sooner

    def identify_group(self, scene, previous):
        self.calls += 1
        self._wait()
        if self.mode == "raise":
            raise ConnectionError("server gone")
        if self.mode == "fail":
            return GroupAnswer(None, "", 0.01, self.name, scene.t, error="transport: 503")
        return GroupAnswer(Group(self.members, scene.t), "stand-in", 0.5, self.name, scene.t, "identify_group@1")

    def select_cell(self, scene, group, space, previous):
        self.calls += 1
        self._wait()
        if self.mode == "fail":
            return CellAnswer(None, "", 0.01, self.name, scene.t, error="not_json: ...")
        row, col = self.cell
        return CellAnswer(space.cell(row, col), "stand-in", 0.5, self.name, scene.t, "select_cell@1")


def make_runtime(tmp_path, text: str, vlm: StandInVlm | None, clock: ManualClock, **profile) -> Runtime:
    path = tmp_path / "tree.yaml"
    path.write_text(text)
    context = Context(io=None, clock=clock, config={})
    if vlm is not None:
        prof = ReasonerProfile(name="vlm", backend="openai", deadline_s=profile.pop("deadline_s", 4.0),
                               max_age_s=profile.pop("max_age_s", 2.0), period_s=profile.pop("period_s", 1.0))
        context.services["reasoner:vlm"] = ReasonerService(prof, clock, reasoner=vlm)
    rt = Runtime(tree=load_tree(path), context=context)
    rt.setup()
    return rt


def wait_for(pred, timeout: float = 3.0) -> None:
    end = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < end, "condition not reached"
        time.sleep(0.005)


def test_offline_by_default(tmp_path):
    clock = ManualClock(5.0)
    rt = make_runtime(tmp_path, GROUP_TREE, None, clock)
    try:
        for _ in range(5):
            publish(scene_at(clock.now()))
            assert rt.tick_once() == Status.SUCCESS
            clock.advance(0.1)
        assert get("/group").members == frozenset({1, 2, 3})
        assert get("/group_source") == "vlm:geometric"
        stats = get("/reasoner_stats")
        assert stats["backend"] == "geometric" and stats["calls"] >= 1 and stats["fallback_s"] == 0.0
    finally:
        rt.shutdown()


def test_slow_vlm_never_delays_a_tick_and_fallback_engages_and_releases(tmp_path):
    clock = ManualClock(5.0)
    vlm = StandInVlm()
    rt = make_runtime(tmp_path, GROUP_TREE, vlm, clock, max_age_s=2.0)
    worst = 0.0
    try:
        sources = []
        for _ in range(20):  # 2 s on the manual clock while the 3 s VLM thinks
            publish(scene_at(clock.now()))
            t0 = time.perf_counter()
            rt.tick_once()
            worst = max(worst, time.perf_counter() - t0)
            sources.append(get("/group_source"))
            clock.advance(0.1)
        assert worst < 0.15, f"a tick took {worst * 1e3:.0f} ms while the VLM was busy"
        assert all(s.startswith("geometric (fallback") for s in sources)
        assert get("/group").members == frozenset({1, 2, 3})  # the geometric answer meanwhile
        assert vlm.calls == 1  # one request in flight, not one per tick

        vlm.release.set()  # the VLM answers {1, 2}, and the tracks agree: member 3 has turned away
        wait_for(lambda: not rt.context.services["reasoner:vlm"].channels["group"].busy
                 or rt.context.services["reasoner:vlm"].channels["group"].poll() is not None)
        publish(scene_at(clock.now(), leaver_turns_at=clock.now() - 1.5))
        rt.tick_once()
        assert get("/group_source") == "vlm:openai"  # the fallback is released
        assert get("/reasoner_stats")["fallback"] == {}  # ...and diagnostics see it released
        assert get("/group").members == frozenset({1, 2})

        vlm.mode, vlm.release = "slow", threading.Event()  # no more answers: it goes stale
        for _ in range(25):
            clock.advance(0.1)
            publish(scene_at(clock.now()))
            rt.tick_once()
        assert get("/group_source").startswith("geometric (fallback")
        stats = get("/reasoner_stats")
        assert stats["fallback_s"] > 2.0 and stats["calls"] >= 2
        assert stats["fallback"] == {"group": True}
    finally:
        vlm.release.set()
        rt.shutdown()


def _answered(rt: Runtime) -> bool:
    channel = rt.context.services["reasoner:vlm"].channels["group"]
    return not channel.busy or channel.poll() is not None


def test_a_well_formed_answer_naming_a_passer_by_does_not_steer(tmp_path):
    """The VLM names person 9 (walking the other way): the tree keeps to 1, 2, 3."""
    clock = ManualClock(5.0)
    vlm = StandInVlm()
    vlm.mode, vlm.members = "ok", frozenset({1, 2, 3})
    rt = make_runtime(tmp_path, GROUP_TREE, vlm, clock, period_s=0.5)
    try:
        for _ in range(3):
            publish(scene_at(clock.now()))
            rt.tick_once()
            wait_for(lambda: _answered(rt))
            clock.advance(0.1)
        vlm.members = frozenset({1, 2, 3, 9})
        for _ in range(15):
            publish(scene_at(clock.now()))
            rt.tick_once()
            wait_for(lambda: _answered(rt))
            clock.advance(0.1)
        publish(scene_at(clock.now()))
        rt.tick_once()
        assert vlm.calls >= 3 and get("/group_source") == "vlm:openai"
        assert get("/group").members == frozenset({1, 2, 3})
    finally:
        rt.shutdown()


@pytest.mark.parametrize("mode", ["fail", "raise"])
def test_failing_vlm_falls_back(tmp_path, mode):
    clock = ManualClock(5.0)
    vlm = StandInVlm()
    vlm.mode = mode
    rt = make_runtime(tmp_path, GROUP_TREE, vlm, clock, period_s=0.5)
    try:
        for _ in range(12):
            publish(scene_at(clock.now()))
            t0 = time.perf_counter()
            assert rt.tick_once() == Status.SUCCESS
            assert time.perf_counter() - t0 < 0.15
            clock.advance(0.1)
            time.sleep(0.002)  # let the worker thread return its (failed) answer
        assert get("/group").members == frozenset({1, 2, 3})
        assert get("/group_source").startswith("geometric (fallback")
        channel = rt.context.services["reasoner:vlm"].channels["group"]
        failures = channel.stats.delivered_error + channel.stats.crashed
        assert failures >= 1 and channel.latest is None
    finally:
        rt.shutdown()


def test_member_leaving_is_reported_and_requeries(tmp_path):
    clock = ManualClock(5.0)
    rt = make_runtime(tmp_path, GROUP_TREE, None, clock)
    try:
        for _ in range(120):  # member 3 turns away at t = 7 s
            publish(scene_at(clock.now(), leaver_turns_at=7.0))
            rt.tick_once()
            clock.advance(0.1)
        events = get("/events")
        assert [(e.kind, e.ids) for e in events] == [("left", frozenset({3}))]
        assert 7.0 < events[0].t < 11.0
        assert get("/requery") == 1
        assert get("/group").members == frozenset({1, 2})
    finally:
        rt.shutdown()


def test_check_membership_change_debounces_and_reports_joins(tmp_path):
    clock = ManualClock(0.0)
    path = tmp_path / "t.yaml"
    path.write_text(GROUP_TREE)
    tree = load_tree(path)
    check = next(n for n in tree.root.iterate() if type(n).__name__ == "CheckMembershipChange")
    check.setup(context=Context(io=None, clock=clock))
    bb = py_trees.blackboard.Blackboard
    timeline = [({1, 2, 3}, 1.0), ({1, 2}, 0.3), ({1, 2, 3}, 1.0), ({1, 2}, 1.0), ({1, 2, 4}, 1.0)]
    for members, dur in timeline:
        for _ in range(round(dur / 0.1)):
            bb.set("/group", Group(frozenset(members), clock.now()))
            check.tick_once()
            clock.advance(0.1)
    events = bb.get("/events")
    assert [(e.kind, sorted(e.ids)) for e in events] == [("left", [3]), ("joined", [4])]
    assert events[0].t == pytest.approx(2.3) and events[1].t == pytest.approx(3.3)  # first seen, not confirmed
    assert bb.get("/requery") == 2


def test_select_cell_uses_fresh_vlm_cell_then_falls_back(tmp_path):
    clock = ManualClock(5.0)
    vlm = StandInVlm()
    vlm.mode = "ok"
    members = frozenset({1, 2, 3})
    rt = make_runtime(tmp_path, CELL_TREE, vlm, clock, max_age_s=2.0, period_s=10.0)
    service = rt.context.services["reasoner:vlm"]
    try:
        publish(scene_at(clock.now()), members)
        rt.tick_once()
        wait_for(lambda: service.channels["cell"].poll() is not None or service.channels["cell"].latest)
        clock.advance(0.1)
        publish(scene_at(clock.now()), members)
        assert rt.tick_once() == Status.SUCCESS
        cell = get("/cell")
        assert (cell.row, cell.col) == (1, 5) and get("/cell_source") == "vlm:openai"
        space = get("/space")
        assert get("/goal").position.tolist() == space.cell(1, 5).position.tolist()  # live centre
        assert get("/goal").yaw == pytest.approx(0.0, abs=1e-6)

        # An obstacle makes the answered cell unsafe: not used, the geometric cell is.
        wall = np.array([space.cell(1, 5).position + np.array([0.1 * k, 0.0]) for k in range(-3, 4)])
        scene = scene_at(clock.now())
        scene = Scene(t=scene.t, robot=scene.robot, tracks=scene.tracks, obstacles=wall)
        publish(scene, members)
        assert rt.tick_once() == Status.SUCCESS
        assert get("/cell_source") == "geometric (fallback: answer now unsafe_cell)"
        assert get("/space").is_safe(get("/cell").row, get("/cell").col)

        # Stale: past max_age the VLM answer is not used any more.
        clock.advance(2.5)
        publish(scene_at(clock.now()), members)
        rt.tick_once()
        assert get("/cell_source").startswith("geometric (fallback")
    finally:
        rt.shutdown()


def test_select_cell_fails_when_no_cell_is_safe(tmp_path):
    clock = ManualClock(5.0)
    rt = make_runtime(tmp_path, CELL_TREE, None, clock)
    try:
        scene = scene_at(clock.now())
        members = frozenset({1, 2, 3})
        cloud = np.array([[x, y] for x in np.arange(0.0, 12.0, 0.3) for y in np.arange(-4.0, 4.5, 0.3)])
        blocked = Scene(t=scene.t, robot=scene.robot, tracks=scene.tracks, obstacles=cloud)
        publish(blocked, members)
        assert not get("/space").safe_cells()
        assert rt.tick_once() == Status.FAILURE  # so that a FixedCell sibling takes over
        assert get("/cell_source").startswith("none:")
    finally:
        rt.shutdown()


def test_select_cell_answer_is_carried_over_a_leaver_but_not_to_another_group(tmp_path):
    clock = ManualClock(5.0)
    vlm = StandInVlm()
    vlm.mode = "ok"
    rt = make_runtime(tmp_path, CELL_TREE, vlm, clock, period_s=10.0)
    service = rt.context.services["reasoner:vlm"]
    try:
        publish(scene_at(clock.now()), frozenset({1, 2, 3}))
        rt.tick_once()
        wait_for(lambda: service.channels["cell"].poll() is not None or service.channels["cell"].latest)
        vlm.mode = "slow"  # the question about the new group is asked but not yet answered
        answered = service.channels["cell"].latest.answer.cell
        _, _, asked_space, _ = service.channels["cell"].latest.request
        publish(scene_at(clock.now()), frozenset({1, 2}))  # member 3 left; the new question is not answered yet
        rt.tick_once()
        assert get("/cell_source") == "vlm:openai"  # the answer, carried to its place beside the smaller group
        cell, space = get("/cell"), get("/space")
        place = asked_space.to_local(np.array([answered.x, answered.y]))
        assert np.linalg.norm(space.to_local(np.array([cell.x, cell.y])) - place) <= 0.5 * np.sqrt(2) + 1e-9
        publish(scene_at(clock.now()), frozenset({9}))  # a group of other people altogether
        rt.tick_once()
        assert get("/cell_source") == "geometric (fallback: answer is about another group)"
        assert isinstance(get("/cell"), Cell)
    finally:
        vlm.release.set()
        rt.shutdown()


def test_latency_model_from_config_delays_answers_in_sim_time(tmp_path):
    """A profile's latency model (sim time): fallback until the modelled answer arrives."""
    clock = ManualClock(5.0)
    path = tmp_path / "tree.yaml"
    path.write_text(GROUP_TREE)
    config = {"reasoners": {"vlm": {"backend": "geometric", "latency": {"fixed_s": 1.0}, "period_s": 0.5}}}
    rt = Runtime(tree=load_tree(path), context=Context(io=None, clock=clock, config=config))
    rt.setup()
    try:
        sources = {}
        for _ in range(30):
            publish(scene_at(clock.now()))
            rt.tick_once()
            sources[round(clock.now() - 5.0, 1)] = get("/group_source")
            clock.advance(0.1)
        assert sources[0.0].startswith("geometric (fallback") and sources[0.9].startswith("geometric (fallback")
        assert sources[1.0] == "vlm:geometric"
        stats = get("/reasoner_stats")
        assert stats["latency_s"] == pytest.approx(1.0)
        assert stats["fallback_s"] == pytest.approx(1.0)
        assert get("/group").members == frozenset({1, 2, 3})
    finally:
        rt.shutdown()


def test_answer_carried_to_a_reshaped_grid_by_position():
    """A grid that gained a row keeps the answered place relative to the group, not its (row, col)."""
    scene = scene_at(10.0)
    members = frozenset({1, 2, 3})
    asked = build_space(scene, members)
    answered = asked.cell(1, 5)
    moved = [tr if tr.id != 2 else walking_track(2, tr.x, tr.y + 0.6, tr.vx, tr.vy, tr.t) for tr in scene.tracks]
    live = build_space(Scene(t=scene.t, robot=scene.robot, tracks=tuple(moved)), members)
    assert (live.n_rows, live.n_cols) != (asked.n_rows, asked.n_cols)
    row, col = _live_slot(answered, asked, live)
    here = live.to_local(live.cell(row, col).position)
    there = asked.to_local(answered.position)
    assert np.abs(here - there).max() <= live.params.delta_m / 2 + 1e-9
    assert _live_slot(answered, asked, asked) == (1, 5)


SIM_TREE = """
format: bt_companion/1
main: T
trees:
  T:
    root:
      type: Sequence
      memory: false
      children:
        - {type: ReadSensors, out: {frame: "{frame}", robot: "{robot}"}}
        - {type: DetectPeople, in: {frame: "{frame}"}, out: {tracks: "{tracks}", obstacles: "{obstacles}"}}
        - type: IdentifyGroup
          params: {reasoner: vlm}
          in: {tracks: "{tracks}", robot: "{robot}", obstacles: "{obstacles}", requery: "{requery}"}
          out: {group: "{group}", source: "{group_source}", stats: "{reasoner_stats}"}
        - type: CheckMembershipChange
          in: {group: "{group}"}
          out: {events: "{events}", requery: "{requery}"}
        - {type: FollowNearest, params: {offset_m: 1.0}, in: {tracks: "{tracks}", robot: "{robot}"},
           out: {command: "{command}"}}
"""


def test_in_the_sim_with_a_modelled_vlm_latency(tmp_path):
    """s3 (a member leaves) in sim time with the paper's Gemini 2.5 Flash Lite latency model."""
    from bt_companion.sim.runner import run_episode

    tree = tmp_path / "t.yaml"
    tree.write_text(SIM_TREE)
    config = {"reasoners": {"vlm": {"backend": "geometric", "latency": {"paper": "gemini-2.5-flash-lite"}}}}
    result = run_episode("s3_member_leaves", tree, seed=0, config=config)
    assert result["reasoner_latency_s"] == pytest.approx(1.12, rel=0.25)  # sim time, not wall time
    assert result["reasoner_calls"] >= 20
    assert 0.5 < result["fallback_s"] < 20.0  # the fallback covers the wait for the first answer
    assert result["group_id_accuracy"] > 0.85
    assert result["membership_change_delay_s"] is not None
