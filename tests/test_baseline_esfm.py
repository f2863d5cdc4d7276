"""The ESFM baseline: the SideBySideSFM skill on hand-fed ticks, and trees/esfm.yaml in the sim."""

from __future__ import annotations

import math

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from bt_companion.model import Group, RobotState, Track, VelocityCommand
from bt_companion.sim.runner import run_episode
from bt_companion.tree.clock import ManualClock
from bt_companion.tree.context import Context
from bt_companion.tree.loader import TreeLoadError, load_tree
from bt_companion.tree.runtime import Runtime

TREE = """
format: bt_companion/1
main: Esfm
trees:
  Esfm:
    root:
      type: SideBySideSFM
      params: {PARAMS}
      in: {group: "{seen_group}", tracks: "{tracks}", robot: "{robot}", obstacles: "{obstacles}"}
      out: {command: "{command}", members: "{group}", goal: "{goal}"}
"""


class _RecordingIO:
    """RobotIO stand-in that records every command."""

    def __init__(self) -> None:
        self.commands: list[VelocityCommand] = []

    def read(self):  # the skill reads its ports, never the io
        raise AssertionError("SideBySideSFM must not read sensors itself")

    def command(self, cmd: VelocityCommand) -> None:
        self.commands.append(cmd)


@pytest.fixture()
def rig(tmp_path):
    path = tmp_path / "esfm.yaml"
    path.write_text(TREE.replace("{PARAMS}", "{}"))
    io, clock = _RecordingIO(), ManualClock()
    rt = Runtime(tree=load_tree(path), context=Context(io=io, clock=clock))
    rt.setup()
    try:
        yield rt, io, clock
    finally:
        rt.shutdown()


def _put(**values: object) -> None:
    for key, value in values.items():
        py_trees.blackboard.Blackboard.set(f"/{key}", value)


def _walkers(t: float, ids: tuple[int, ...] = (1, 2, 3)) -> tuple[Track, ...]:
    """Three abreast walking +x at 1 m/s (y = 0.8, 0, -0.8), plus id 4 standing at (x, -3)."""
    lanes = {1: 0.8, 2: 0.0, 3: -0.8}
    out = [Track(id=i, t=t, x=t, y=lanes[i], vx=1.0) for i in ids if i in lanes]
    if 4 in ids:
        out.append(Track(id=4, t=t, x=t, y=-3.0))
    return tuple(out)


def _tick(rt, clock, robot: RobotState, tracks: tuple[Track, ...], group: Group | None) -> Status:
    _put(robot=robot, tracks=tracks, seen_group=group, obstacles=np.zeros((0, 2)))
    status = rt.tick_once()
    clock.advance(0.1)
    return status


def test_no_group_yet_stops(rig):
    rt, io, clock = rig
    status = _tick(rt, clock, RobotState(t=0.0, x=0.0, y=-2.0, yaw=0.0), _walkers(0.0), None)
    assert status == Status.FAILURE
    assert io.commands[-1].is_zero()


def test_the_first_group_is_latched_and_later_answers_are_ignored(rig):
    rt, _io, clock = rig
    robot = RobotState(t=0.0, x=-1.0, y=-2.5, yaw=0.0)
    assert _tick(rt, clock, robot, _walkers(0.0), Group(frozenset({1, 2, 3}), t=0.0)) == Status.RUNNING
    # the reasoner now says 3 left and 4 joined: the ESFM keeps 1, 2, 3 and treats 4 as a stranger
    assert _tick(rt, clock, robot, _walkers(0.1, (1, 2, 3, 4)), Group(frozenset({1, 2, 4}), t=0.1)) == Status.RUNNING
    believed = py_trees.blackboard.Blackboard.get("/group")
    assert believed.members == frozenset({1, 2, 3})
    goal = py_trees.blackboard.Blackboard.get("/goal")
    assert goal.y == pytest.approx(-1.8)  # beside the centroid of 1-3, on the robot's (right) side
    assert goal.x == pytest.approx(0.1)
    # only two of the latched members are tracked: the centroid is theirs
    _tick(rt, clock, robot, _walkers(0.2, (1, 2)), Group(frozenset({1, 2}), t=0.2))
    assert py_trees.blackboard.Blackboard.get("/group").members == frozenset({1, 2})
    assert py_trees.blackboard.Blackboard.get("/goal").y == pytest.approx(0.4 - 0.4 - 1.0)


def test_it_drives_toward_the_side_by_side_point_within_the_limits(rig):
    rt, io, clock = rig
    x, y, vx, vy = -3.0, -3.0, 0.0, 0.0
    group = Group(frozenset({1, 2, 3}), t=0.0)
    for k in range(100):
        t = k * 0.1
        status = _tick(rt, clock, RobotState(t=t, x=x, y=y, yaw=0.0, vx=vx, vy=vy), _walkers(t), group)
        assert status == Status.RUNNING
        cmd = io.commands[-1]
        assert math.hypot(cmd.vx, cmd.vy) <= 1.5 + 1e-9
        vx, vy = cmd.vx, cmd.vy
        x, y = x + 0.1 * vx, y + 0.1 * vy
    assert abs(x - 9.9) < 0.5  # caught up from 3 m behind: level with the group (now at x = 9.9)
    assert -3.0 < y < -1.5  # beside its outermost member, on the right


def test_the_side_is_kept_once_the_group_walks(rig):
    """Pushed past the group's middle, the robot does not switch sides (it would cut across them)."""
    rt, _io, clock = rig
    group = Group(frozenset({1, 2, 3}), t=0.0)
    _tick(rt, clock, RobotState(t=0.0, x=-1.0, y=-2.5, yaw=0.0), _walkers(0.0), group)
    _tick(rt, clock, RobotState(t=0.1, x=-1.0, y=2.5, yaw=0.0), _walkers(0.1), group)
    assert py_trees.blackboard.Blackboard.get("/goal").y == pytest.approx(-1.8)


def test_none_of_the_latched_members_tracked_stops(rig):
    rt, io, clock = rig
    robot = RobotState(t=0.0, x=0.0, y=-2.0, yaw=0.0)
    _tick(rt, clock, robot, _walkers(0.0, (1, 2)), Group(frozenset({1, 2}), t=0.0))
    status = _tick(rt, clock, robot, _walkers(0.1, (3, 4)), Group(frozenset({3, 4}), t=0.1))
    assert status == Status.FAILURE
    assert io.commands[-1].is_zero()
    assert py_trees.blackboard.Blackboard.get("/group").members == frozenset()


def test_bad_parameters_fail_when_the_tree_loads(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(TREE.replace("{PARAMS}", "{anisotropy: 2.0}"))
    with pytest.raises(TreeLoadError, match=r"bad\.yaml:\d+ .*parameter 'anisotropy' must be <= 1"):
        load_tree(path)
    path.write_text(TREE.replace("{PARAMS}", "{side_distanse_m: 1.0}"))
    with pytest.raises(TreeLoadError, match="did you mean 'side_distance_m'"):
        load_tree(path)


@pytest.mark.slow
def test_esfm_tree_walks_with_the_group_in_s3():
    result = run_episode("s3_member_leaves", "esfm", seed=0, perception="oracle", duration_s=8.0)
    assert result["tree"] == "ESFM"
    assert result["ticks"] >= 75 and result["commands"] >= 75
    assert result["robot_distance_m"] > 5.0  # the group walks ~8 m in 8 s; the robot went with it
    assert result["collision"] is False
    assert result["lag_max_s"] == 0.0 and result["success"] is True
    assert result["min_member_distance_m"] > 0.45  # beside, never in anyone's intimate zone
    assert result["group_id_accuracy"] == 1.0  # latched 1, 2, 3: right until 3 leaves at 14 s


@pytest.mark.slow
def test_esfm_keeps_the_leaver_in_s3_and_loses_the_group():
    """What the paper reports of the ESFM in S3: membership fixed at the start, so the centroid it
    walks beside still counts member 3 after 3 has left (t = 14 s of 40 s), and the robot ends
    far from the two who stayed."""
    result = run_episode("s3_member_leaves", "esfm", seed=0, perception="oracle")
    assert result["collision"] is False
    assert result["group_id_accuracy"] < 0.9  # its belief {1, 2, 3} is wrong from 14 s on
    assert "lost_group" in result["failure_labels"]
