"""TrackWithMPPICBF in a loaded tree: sends commands, stops on bad or stale goals, reports the shield."""

from __future__ import annotations

import math
from contextlib import contextmanager

import numpy as np
import py_trees
import pytest
import torch
from py_trees.common import Status

from bt_companion.cli import main
from bt_companion.control.cbf import cbf_margin
from bt_companion.control.motion import step_pose
from bt_companion.errors import ConfigError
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


@contextmanager
def _rig_with(tmp_path, params: str = ""):
    """A runtime with the tree above, ``params`` added to the skill's (YAML flow text)."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    path = tmp_path / "track.yaml"
    path.write_text(TREE.replace("samples: 400", "samples: 400" + (", " + params if params else "")))
    io, clock = _RecordingIO(), ManualClock()
    rt = Runtime(tree=load_tree(path), context=Context(io=io, clock=clock))
    rt.setup()
    try:
        yield rt, io, clock
    finally:
        rt.shutdown()
        torch.set_num_threads(old)


@pytest.fixture()
def rig(tmp_path):
    with _rig_with(tmp_path) as r:
        yield r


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
    assert Runtime.blackboard_get("/shield_active") is False  # nobody near, no obstacles: nothing to shield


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


def test_no_admissible_command_escapes_rather_than_standing_in_the_way(rig):
    rt, io, _ = rig
    # moving fast at someone who walks straight at the robot, too close to keep the condition:
    # no command restores it in one step, but getting out of the way beats braking in place
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0, vx=1.6)
    person = Track(id=1, t=0.0, x=1.02, y=0.0, vx=-1.5, vy=0.0)
    _put(robot=robot, goal=Goal(4.0, 0.0, t=0.0), tracks=(person,), obstacles=None)
    assert rt.tick_once() == Status.RUNNING
    sent = io.commands[-1]
    assert not sent.is_zero() and sent.vx < robot.vx  # slowing and turning away, not driving on
    assert Runtime.blackboard_get("/shield_active") is True
    assert Runtime.blackboard_get("/stop_reason") == ""
    p0 = np.array([0.0, 0.0])
    q0, q1 = np.array([[1.02, 0.0]]), np.array([[1.02 - 0.15, 0.0]])  # the person one step on

    def margin(cmd: VelocityCommand) -> float:
        p1 = np.array(step_pose((0.0, 0.0, 0.0), np.array([cmd.vx, cmd.vy, cmd.wz]), 0.1)[:2])
        return float(cbf_margin(p0, p1, q0, q1, 1.0, 0.2).min())

    brake = VelocityCommand(max(robot.vx - 0.1 * 2.0, 0.0), 0.0, 0.0)  # the hardest brake the limits allow
    assert margin(sent) > margin(brake)


def test_bad_parameters_are_caught_when_the_tree_loads(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(TREE.replace("samples: 400", "samples: 400, tracking_frame: robot"))
    with pytest.raises(Exception, match="tracking_frame"):
        load_tree(path)


def _shielded_tick(rt, io, robot: RobotState, person: Track) -> tuple[Status, VelocityCommand]:
    _put(robot=robot, goal=Goal(4.0, 0.0, t=0.0), tracks=(person,), obstacles=None)
    status = rt.tick_once()
    return status, io.commands[-1]


def _margin(robot: RobotState, cmd: VelocityCommand, person: Track) -> float:
    """h(x1) - (1 - gamma) h(x0) of ``cmd`` against a standing ``person`` (r = 1, gamma = 0.2)."""
    p0 = np.array([robot.x, robot.y])
    p1 = np.array(step_pose((robot.x, robot.y, robot.yaw), np.array([cmd.vx, cmd.vy, cmd.wz]), 0.1)[:2])
    q = np.array([[person.x, person.y]])
    return float(cbf_margin(p0, p1, q, q, 1.0, 0.2).min())


def test_the_shield_acts_when_mppi_drives_at_a_person(tmp_path):
    # w_cbf = 0: MPPI ignores the person and heads for the goal behind them at 1 m/s. From
    # h0 = 1.5^2 - 1 = 1.25 the condition needs |p1 - q| >= sqrt(1 + 0.8 h0) = 1.414 m, i.e.
    # vx <= 0.86 m/s straight on; the admissible box from 1 m/s is [0.8, 1.2]: feasible, but only
    # by braking or swerving, which the shield must do.
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0, vx=1.0)
    person = Track(id=1, t=0.0, x=1.5, y=0.0)
    with _rig_with(tmp_path, "w_cbf: 0") as (rt, io, _):
        status, cmd = _shielded_tick(rt, io, robot, person)
        assert status == Status.RUNNING
        assert Runtime.blackboard_get("/shield_active") is True
        result = rt.tree.root.last_result
        assert _margin(robot, result.nominal, person) < 0  # MPPI's own command broke the condition
        assert _margin(robot, cmd, person) >= -1e-9  # the one sent keeps it
        assert cmd == result.command and result.safe


def test_the_shield_leaves_a_safe_command_alone(rig):
    rt, io, _ = rig
    # the same drive, the person 5 m to the side: the CBF condition holds for any admissible command
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0, vx=1.0)
    person = Track(id=1, t=0.0, x=1.5, y=5.0)
    status, cmd = _shielded_tick(rt, io, robot, person)
    assert status == Status.RUNNING
    assert Runtime.blackboard_get("/shield_active") is False
    result = rt.tree.root.last_result
    assert cmd == result.nominal  # sent as MPPI planned it
    assert _margin(robot, cmd, person) >= 0


def _params_line(path) -> int:
    return next(i for i, line in enumerate(path.read_text().splitlines(), 1) if "params:" in line)


BAD_CONFIGS = [
    ("device: cuda", "device", "CUDA is not available"),
    ("device: banana", "device", "unknown torch device"),
    ("costmap_size_m: 2, costmap_resolution_m: 1", "costmap_resolution_m", "too coarse"),
]


@pytest.mark.parametrize(("params", "name", "why"), BAD_CONFIGS)
def test_bad_core_configurations_fail_validation_in_one_line(write_yaml, capsys, params, name, why):
    if "cuda" in params and torch.cuda.is_available():
        pytest.skip("CUDA is present here")
    path = write_yaml("bad.yaml", TREE.replace("samples: 400", "samples: 400, " + params))
    assert main(["tree", "validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"error: bad.yaml:{_params_line(path)} ")  # file:line of the skill's params
    assert f"'{name}'" in err and why in err


@pytest.mark.parametrize(("params", "name", "why"), BAD_CONFIGS)
def test_bad_core_configurations_fail_when_the_tree_loads(tmp_path, params, name, why):
    if "cuda" in params and torch.cuda.is_available():
        pytest.skip("CUDA is present here")
    path = tmp_path / "bad.yaml"
    path.write_text(TREE.replace("samples: 400", "samples: 400, " + params))
    with pytest.raises(Exception, match=f"bad.yaml:{_params_line(path)} .*'{name}'.*{why}"):
        load_tree(path)


def test_an_empty_device_takes_the_run_config_and_a_bad_one_is_a_config_error(tmp_path):
    path = tmp_path / "track.yaml"
    path.write_text(TREE)
    ok = Runtime(tree=load_tree(path), context=Context(io=_RecordingIO(), clock=ManualClock(),
                                                       config={"control": {"device": "cpu"}}))
    ok.setup()
    assert ok.tree.root.controller.device.type == "cpu"
    ok.shutdown()
    rt = Runtime(tree=load_tree(path), context=Context(io=_RecordingIO(), clock=ManualClock(),
                                                       config={"control": {"device": "banana"}}))
    with pytest.raises(ConfigError, match=r"control\.device.*unknown torch device 'banana'"):
        rt.setup()
