"""The paper's ablations as trees (Vu & Liu, Table III): each is the companion with one part taken out.

- ``companion_no_group_detection``: IdentifyGroup ``freeze: true`` (the first group, kept);
- ``companion_no_space``: CentroidRadiusGoal (``reasoning/centroid_goal.py``) instead of the grid;
- ``companion_no_cbf``: TrackWithMPPICBF ``w_cbf: 0, shield: false``.

What is asserted is that the part is really gone (the frozen group ignores a newcomer, the goal
comes from no grid, the command is not the CBF's), not how well the ablation does: that is the
bench's to measure.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import py_trees
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from py_trees.common import Status
from reasoning_helpers import walking_track

from bt_companion.control.cbf import cbf_margin
from bt_companion.control.mppi import MPPICBF, MPPIConfig
from bt_companion.model import Goal, Group, RobotState, Scene, Track
from bt_companion.reasoning.centroid_goal import SOURCE, CentroidGoalConfig, centroid_radius_goal
from bt_companion.tree.clock import ManualClock
from bt_companion.tree.context import Context
from bt_companion.tree.loader import TreeLoadError, load_tree
from bt_companion.tree.runtime import Runtime

TREES = Path(__file__).parents[1] / "trees"
ABLATIONS = ("companion_no_group_detection", "companion_no_space", "companion_no_cbf")


def _skills(tree_name: str) -> dict[str, list[py_trees.behaviour.Behaviour]]:
    """The loaded tree's nodes by skill type."""
    tree = load_tree(TREES / f"{tree_name}.yaml")
    out: dict[str, list[py_trees.behaviour.Behaviour]] = {}
    for node in tree.root.iterate():
        out.setdefault(type(node).__name__, []).append(node)
    return out


# -- the trees ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ABLATIONS)
def test_each_ablation_tree_loads_with_the_companion_s_sensing_and_fallback(name):
    skills = _skills(name)
    for kind in ("ReadSensors", "FreshData", "DetectPeople", "IdentifyGroup", "CheckMembershipChange",
                 "GroupVisible", "TrackWithMPPICBF", "Stop"):
        assert kind in skills, f"{name} lacks {kind}"


def test_only_the_named_part_is_taken_out():
    frozen = _skills("companion_no_group_detection")
    assert frozen["IdentifyGroup"][0].params.freeze is True
    assert frozen["TrackWithMPPICBF"][0].params.shield is True and frozen["TrackWithMPPICBF"][0].params.w_cbf > 0

    no_space = _skills("companion_no_space")
    assert "CentroidRadiusGoal" in no_space
    assert not {"BuildInteractionSpace", "SelectCell", "FixedCell"} & set(no_space)
    assert no_space["IdentifyGroup"][0].params.freeze is False

    no_cbf = _skills("companion_no_cbf")
    track = no_cbf["TrackWithMPPICBF"][0]
    assert track.params.w_cbf == 0 and track.params.shield is False
    assert {"BuildInteractionSpace", "SelectCell", "FixedCell"} <= set(no_cbf)
    assert no_cbf["IdentifyGroup"][0].params.freeze is False


def test_the_companion_tree_keeps_its_defaults():
    companion = _skills("companion")
    assert companion["IdentifyGroup"][0].params.freeze is False
    track = companion["TrackWithMPPICBF"][0]
    assert track.params.shield is True and track.params.w_cbf == MPPIConfig().w_cbf


# -- the centroid-radius goal (no interaction space) ---------------------------------------------
def _scene(robot_xy: tuple[float, float], tracks: tuple[Track, ...]) -> Scene:
    return Scene(t=3.0, robot=RobotState(t=3.0, x=robot_xy[0], y=robot_xy[1], yaw=0.0), tracks=tracks,
                 obstacles=np.zeros((0, 2)))


PAIR = (Track(id=1, t=3.0, x=0.0, y=0.0, vx=1.0), Track(id=2, t=3.0, x=0.0, y=2.0, vx=1.0),
        Track(id=9, t=3.0, x=10.0, y=10.0))  # 9 is a stranger: not part of the centroid


def test_goal_is_the_circle_point_nearest_the_robot():
    # centroid (0, 1); the farthest member is 1 m from it; gap 1 m: radius 2 m
    goal = centroid_radius_goal(_scene((3.0, 1.0), PAIR), frozenset({1, 2}))
    assert (goal.x, goal.y) == pytest.approx((2.0, 1.0))
    assert goal.yaw == pytest.approx(0.0)  # facing the way the members walk
    assert goal.source == SOURCE and goal.t == 3.0
    below = centroid_radius_goal(_scene((0.0, -5.0), PAIR), frozenset({1, 2}), CentroidGoalConfig(gap_m=0.5))
    assert (below.x, below.y) == pytest.approx((0.0, -0.5))  # radius 1.5 m, straight towards the robot


def test_goal_of_a_standing_group_has_no_yaw_and_a_robot_on_the_centroid_goes_right():
    standing = tuple(Track(id=tr.id, t=tr.t, x=tr.x, y=tr.y) for tr in PAIR)
    goal = centroid_radius_goal(_scene((0.0, 1.0), standing), frozenset({1, 2}))
    assert goal.yaw is None
    assert (goal.x, goal.y) == pytest.approx((0.0, -1.0))  # the group's right in odom: -y
    walking_left = tuple(Track(id=tr.id, t=tr.t, x=tr.x, y=tr.y, vy=1.0) for tr in PAIR)
    goal = centroid_radius_goal(_scene((0.0, 1.0), walking_left), frozenset({1, 2}))
    assert goal.yaw == pytest.approx(math.pi / 2)
    assert (goal.x, goal.y) == pytest.approx((2.0, 1.0))  # the right of a group walking +y is +x


def test_goal_without_a_tracked_member_is_an_error_and_gap_must_be_positive():
    with pytest.raises(ValueError, match="no member"):
        centroid_radius_goal(_scene((0.0, 0.0), PAIR), frozenset({5}))
    with pytest.raises(ValueError, match="gap_m"):
        CentroidGoalConfig(gap_m=0.0)


@given(st.lists(st.tuples(st.floats(-20, 20), st.floats(-20, 20)), min_size=1, max_size=12),
       st.tuples(st.floats(-30, 30), st.floats(-30, 30)), st.floats(0.1, 3.0))
def test_goal_clears_every_member_by_the_gap(people, robot, gap):
    tracks = tuple(Track(id=i, t=0.0, x=x, y=y) for i, (x, y) in enumerate(people))
    goal = centroid_radius_goal(_scene(robot, tracks), frozenset(range(len(tracks))), CentroidGoalConfig(gap_m=gap))
    pts = np.array(people)
    assert np.min(np.linalg.norm(pts - goal.position, axis=1)) >= gap - 1e-6


def test_centroid_radius_goal_skill_writes_the_goal_and_rejects_a_bad_gap(tmp_path):
    path = tmp_path / "t.yaml"
    path.write_text("""
format: bt_companion/1
main: T
trees:
  T:
    root: {type: CentroidRadiusGoal, in: {group: "{group}", tracks: "{tracks}", robot: "{robot}"},
           out: {goal: "{goal}", source: "{src}"}}
""")
    clock = ManualClock(3.0)
    rt = Runtime(tree=load_tree(path), context=Context(io=None, clock=clock))
    rt.setup()
    try:
        bb = py_trees.blackboard.Blackboard
        scene = _scene((3.0, 1.0), PAIR)
        bb.set("/tracks", scene.tracks)
        bb.set("/robot", scene.robot)
        bb.set("/group", Group(frozenset({7}), 3.0))
        assert rt.tick_once() == Status.FAILURE  # nobody of the group is tracked
        bb.set("/group", Group(frozenset({1, 2}), 3.0))
        assert rt.tick_once() == Status.SUCCESS
        goal = bb.get("/goal")
        assert (goal.x, goal.y) == pytest.approx((2.0, 1.0)) and bb.get("/src") == SOURCE
    finally:
        rt.shutdown()
    bad = path.read_text().replace("type: CentroidRadiusGoal,", "type: CentroidRadiusGoal, params: {gap_m: -1},")
    path.write_text(bad)
    with pytest.raises(TreeLoadError, match="gap_m"):
        load_tree(path)


# -- the frozen group (no group detection) -------------------------------------------------------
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
          params: {reasoner: vlm, freeze: FREEZE}
          in: {tracks: "{tracks}", robot: "{robot}", obstacles: "{obstacles}", requery: "{requery}"}
          out: {group: "{group}", source: "{group_source}", stats: "{reasoner_stats}"}
        - type: CheckMembershipChange
          params: {confirm_s: 0.5}
          in: {group: "{group}"}
          out: {events: "{events}", requery: "{requery}", change: "{change}"}
"""


def _walk_scene(t: float, newcomer_from: float = 3.0, leaver_vanishes: float = 9.0) -> Scene:
    """Members 1, 2, 3 walk +x at 1.1 m/s beside the robot; from ``newcomer_from`` person 4 walks
    in step with them on their left (as if they had walked together all along); member 3 is no
    longer tracked from ``leaver_vanishes``."""
    x = 1.1 * t
    tracks = [walking_track(1, x, 0.0, 1.1, 0.0, t), walking_track(2, x + 0.2, 0.8, 1.1, 0.0, t)]
    if t < leaver_vanishes:
        tracks.append(walking_track(3, x - 0.5, 0.4, 1.1, 0.0, t))
    if t >= newcomer_from:
        tracks.append(walking_track(4, x, 1.6, 1.1, 0.0, t))
    robot = RobotState(t=t, x=x, y=-1.2, yaw=0.0, vx=1.1)
    return Scene(t=t, robot=robot, tracks=tuple(tracks), obstacles=np.zeros((0, 2)))


def _run_group_tree(tmp_path, freeze: bool, seconds: float) -> list[tuple[float, frozenset[int], str]]:
    path = tmp_path / "group.yaml"
    path.write_text(GROUP_TREE.replace("FREEZE", "true" if freeze else "false"))
    clock = ManualClock(0.0)
    rt = Runtime(tree=load_tree(path), context=Context(io=None, clock=clock, config={}))
    rt.setup()
    bb = py_trees.blackboard.Blackboard
    seen: list[tuple[float, frozenset[int], str]] = []
    try:
        for _ in range(round(seconds / 0.1)):
            scene = _walk_scene(clock.now())
            bb.set("/tracks", scene.tracks)
            bb.set("/robot", scene.robot)
            bb.set("/obstacles", scene.obstacles)
            rt.tick_once()
            group = bb.get("/group") if bb.exists("/group") else None
            seen.append((clock.now(), group.members if group is not None else frozenset(),
                         str(bb.get("/group_source"))))
            clock.advance(0.1)
        seen.append((clock.now(), frozenset(), f"calls={bb.get('/reasoner_stats')['calls']}"))
    finally:
        rt.shutdown()
    return seen


def test_without_freeze_the_newcomer_walking_with_the_group_is_added(tmp_path):
    """The control case: the live companion takes person 4 in, so the frozen test below means something."""
    seen = _run_group_tree(tmp_path, freeze=False, seconds=8.0)
    assert any(4 in members for _, members, _ in seen[:-1])


def test_frozen_group_keeps_the_first_group_and_never_asks_again(tmp_path):
    seen = _run_group_tree(tmp_path, freeze=True, seconds=12.0)
    ticks, calls = seen[:-1], int(seen[-1][2].removeprefix("calls="))
    first = next(members for _, members, _ in ticks if members)
    assert first == frozenset({1, 2, 3})
    after = [(t, members, source) for t, members, source in ticks if t > 0.5]
    assert all(4 not in members for _, members, _ in after)  # the newcomer is never added
    assert all(source == "frozen" for _, _, source in after)
    # a member no longer tracked drops out (the rest are still followed); nothing else changes
    assert {members for t, members, _ in after if t < 9.0} == {frozenset({1, 2, 3})}
    assert {members for t, members, _ in after if t >= 9.0} == {frozenset({1, 2})}
    assert calls <= 2  # asked on the first tick(s) only, never again (not on the requery at t ~ 9.5)


def test_frozen_group_is_lost_when_none_of_its_members_is_tracked(tmp_path):
    path = tmp_path / "group.yaml"
    path.write_text(GROUP_TREE.replace("FREEZE", "true"))
    clock = ManualClock(0.0)
    rt = Runtime(tree=load_tree(path), context=Context(io=None, clock=clock, config={}))
    rt.setup()
    bb = py_trees.blackboard.Blackboard
    try:
        scene = _walk_scene(0.0)
        for key, value in (("/tracks", scene.tracks), ("/robot", scene.robot), ("/obstacles", scene.obstacles)):
            bb.set(key, value)
        assert rt.tick_once() == Status.SUCCESS
        clock.advance(0.1)
        strangers = (walking_track(40, 0.0, 0.5, 1.1, 0.0, 0.1), walking_track(41, 0.0, 1.2, 1.1, 0.0, 0.1))
        bb.set("/tracks", strangers)
        bb.set("/robot", RobotState(t=0.1, x=0.1, y=-1.2, yaw=0.0))
        assert rt.tick_once() == Status.FAILURE  # new IDs are nobody the frozen group knows
        assert bb.get("/group_source") == "frozen: group lost"
    finally:
        rt.shutdown()


def test_freeze_must_be_a_bool(tmp_path):
    path = tmp_path / "group.yaml"
    path.write_text(GROUP_TREE.replace("FREEZE", "'yes'"))
    with pytest.raises(TreeLoadError, match="freeze"):
        load_tree(path)


# -- no CBF: neither the cost nor the shield -----------------------------------------------------
def _command(config: MPPIConfig):
    """One command towards (3, 0) with a person standing in the way at (1.6, 0): straight on at
    1.2 m/s breaks the CBF condition, braking or sidestepping within the limits keeps it."""
    torch.set_num_threads(1)
    ctl = MPPICBF(config)
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0, vx=1.2)
    person = (Track(id=1, t=0.0, x=1.6, y=0.0),)
    return ctl, ctl.command(robot, Goal(3.0, 0.0, 0.0), person), robot, person


def test_no_cbf_removes_the_cbf_cost_and_the_shield():
    with_cbf, res_cbf, robot, person = _command(MPPIConfig(samples=400, seed=1))
    without, res_off, _, _ = _command(MPPIConfig(samples=400, seed=1, w_cbf=0.0, shield=False))
    assert "cbf" in [t.name for t in with_cbf.terms if t.active]
    assert "cbf" not in [t.name for t in without.terms if t.active]

    def margin(cmd) -> float:
        p1 = np.array([robot.x + 0.1 * cmd.vx, robot.y + 0.1 * cmd.vy])
        people = np.array([[tr.x, tr.y] for tr in person])
        return float(cbf_margin(np.array([robot.x, robot.y]), p1, people, people, 1.0, 0.2).min())

    # with the CBF the command keeps the condition; without it the robot drives on at the person
    assert res_cbf.safe and res_cbf.shield_active and margin(res_cbf.command) >= -1e-6
    assert margin(res_off.command) < 0.0
    assert res_off.command.vx > res_cbf.command.vx + 0.3
    assert res_off.shield_active is False and res_off.safe is True
    assert res_off.command == res_off.nominal  # nothing projected it
    assert res_off.cbf_margin == pytest.approx(margin(res_off.command), abs=1e-6)


def test_the_no_cbf_tree_builds_a_controller_without_either(tmp_path):
    track = _skills("companion_no_cbf")["TrackWithMPPICBF"][0]

    class _IO:
        def command(self, cmd) -> None:
            pass

    track.setup(context=Context(io=_IO(), clock=ManualClock(0.0), config={}))
    ctl = track.controller
    assert ctl.config.shield is False and ctl.config.w_cbf == 0.0
    assert "cbf" not in [t.name for t in ctl.terms if t.active]


def test_shield_must_be_a_bool(tmp_path):
    path = tmp_path / "t.yaml"
    path.write_text("""
format: bt_companion/1
main: T
trees:
  T:
    root: {type: TrackWithMPPICBF, params: {shield: 0}, in: {goal: "{goal}", robot: "{robot}"}}
""")
    with pytest.raises(TreeLoadError, match="shield"):
        load_tree(path)


# -- in the sim ------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("name", ABLATIONS)
def test_each_ablation_ticks_and_moves_in_s3(name):
    from bt_companion.sim.runner import run_episode

    m = run_episode("s3_member_leaves", str(TREES / f"{name}.yaml"), seed=0, perception="oracle", duration_s=8)
    assert m["ticks"] >= 75 and m["commands"] >= 75
    assert m["robot_distance_m"] > 5.0  # it walked with the group (1.1 m/s for 8 s)
    assert m["min_member_distance_m"] is not None

