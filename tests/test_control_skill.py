"""TrackWithMPPICBF in a loaded tree: sends commands, stops on bad or stale goals, reports the shield."""

from __future__ import annotations

import math

import numpy as np
import py_trees
import pytest
import torch
from py_trees.common import Status

from bt_companion.control.motion import step_pose
from bt_companion.model import Goal, RobotState, Track, VelocityCommand
from bt_companion.tree.clock import ManualClock
from bt_companion.tree.context import Context
from bt_companion.tree.loader import load_tree
from bt_companion.tree.runtime import Runtime

TREE = """
format: bt_companion/1
main: Track
trees:
  Track:
    root:
      type: TrackWithMPPICBF
      params: {samples: 400, goal_timeout_s: 1.0}
      in: {goal: "{goal}", robot: "{robot}", tracks: "{tracks}", obstacles: "{obstacles}"}
      out: {command: "{command}", shield_active: "{shield_active}", best_trajectory: "{plan}",
            stop_reason: "{stop_reason}"}
"""


class _RecordingIO:
    """RobotIO stand-in that records every command."""

    def __init__(self) -> None:
        self.commands: list[VelocityCommand] = []

    def read(self):  # the skill reads its ports, never the io
        raise AssertionError("TrackWithMPPICBF must not read sensors itself")

    def command(self, cmd: VelocityCommand) -> None:
        self.commands.append(cmd)


@pytest.fixture()
def rig(tmp_path):
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    path = tmp_path / "track.yaml"
    path.write_text(TREE)
    io, clock = _RecordingIO(), ManualClock()
    rt = Runtime(tree=load_tree(path), context=Context(io=io, clock=clock))
    rt.setup()
    yield rt, io, clock
    rt.shutdown()
    torch.set_num_threads(old)


def _put(**values) -> None:
    for key, value in values.items():
        if value is not None:
            py_trees.blackboard.Blackboard.set(f"/{key}", value)


def _drive(rt, io, clock, goal: Goal, steps: int, tracks=(), obstacles=None) -> list[Status]:
    """Tick with a perfect base: the pose follows each command for one 0.1 s step."""
    pose, v, statuses = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), []
    for _ in range(steps):
        t = clock.now()
        _put(robot=RobotState(t=t, x=pose[0], y=pose[1], yaw=pose[2], vx=v[0], vy=v[1], wz=v[2]),
             goal=Goal(goal.x, goal.y, goal.yaw, t=t), tracks=tuple(tracks), obstacles=obstacles)
        statuses.append(rt.tick_once())
        cmd = io.commands[-1]
        v = (cmd.vx, cmd.vy, cmd.wz)
        pose = step_pose(pose, np.array(v), 0.1)
        clock.advance(0.1)
    return statuses


def test_drives_to_the_goal_and_publishes_its_plan(rig):
    rt, io, clock = rig
    statuses = _drive(rt, io, clock, Goal(2.0, 1.0, 0.0), 40)
    assert all(s == Status.RUNNING for s in statuses)
    assert len(io.commands) == 40
    plan = Runtime.blackboard_get("/plan")
    assert plan.shape == (31, 3)
    assert math.hypot(plan[0, 0] - 2.0, plan[0, 1] - 1.0) < 0.25  # the robot got there
    assert Runtime.blackboard_get("/stop_reason") == ""
    assert Runtime.blackboard_get("/shield_active") in (True, False)


def test_missing_goal_stops(rig):
    rt, io, _ = rig
    _put(robot=RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0), tracks=())
    assert rt.tick_once() == Status.FAILURE
    assert io.commands[-1].is_zero()
    assert Runtime.blackboard_get("/stop_reason") == "no goal"
    py_trees.blackboard.Blackboard.set("/goal", None)  # None on the blackboard is "missing", not a crash
    assert rt.tick_once() == Status.FAILURE
    assert Runtime.blackboard_get("/stop_reason") == "no goal"


def test_stale_goal_stops(rig):
    rt, io, clock = rig
    clock.advance(5.0)
    _put(robot=RobotState(t=5.0, x=0.0, y=0.0, yaw=0.0), goal=Goal(2.0, 0.0, t=1.0), tracks=(), obstacles=None)
    assert rt.tick_once() == Status.FAILURE
    assert io.commands[-1].is_zero()
    assert "goal is 4.00 s old" in Runtime.blackboard_get("/stop_reason")


def test_goal_inside_an_obstacle_stops_without_crashing(rig):
    rt, io, _ = rig
    wall = np.array([[2.0, y] for y in np.arange(-1.0, 1.0, 0.05)])
    _put(robot=RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0), goal=Goal(2.05, 0.0, t=0.0), tracks=(), obstacles=wall)
    assert rt.tick_once() == Status.FAILURE
    assert io.commands[-1].is_zero()
    assert "inside an obstacle" in Runtime.blackboard_get("/stop_reason")
    assert Runtime.blackboard_get("/plan").shape == (0, 3)


def test_goal_out_of_reach_stops(rig):
    rt, io, _ = rig
    _put(robot=RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0), goal=Goal(100.0, 0.0, t=0.0), tracks=(), obstacles=None)
    assert rt.tick_once() == Status.FAILURE
    assert io.commands[-1].is_zero()
    assert "out of reach" in Runtime.blackboard_get("/stop_reason")


def test_no_admissible_command_stops_and_reports_the_shield(rig):
    rt, io, _ = rig
    # moving fast at someone who walks straight at the robot, too close to brake or dodge
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0, vx=1.6)
    person = Track(id=1, t=0.0, x=1.02, y=0.0, vx=-1.5, vy=0.0)
    _put(robot=robot, goal=Goal(4.0, 0.0, t=0.0), tracks=(person,), obstacles=None)
    assert rt.tick_once() == Status.FAILURE
    assert io.commands[-1].is_zero()
    assert Runtime.blackboard_get("/shield_active") is True
    assert "CBF" in Runtime.blackboard_get("/stop_reason")


def test_bad_parameters_are_caught_when_the_tree_loads(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(TREE.replace("samples: 400", "samples: 400, tracking_frame: robot"))
    with pytest.raises(Exception, match="tracking_frame"):
        load_tree(path)
