"""/diagnostics levels say what the robot is doing: OK accompanying, WARN on a fallback (named), ERROR stopped (why).

No ROS graph: the decision from plain inputs, the failing-leaf walk on a py_trees tree, the
gate's zeroing rules from a real CommandGate, and the whole message from a Runtime ticking a
loaded tree behind the gate on a manual clock, serialized and read back as the node publishes
it and a bag stores it.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from bt_companion.clock import ManualClock
from bt_companion.control.gate import CommandGate, gate_io
from bt_companion.io import SensorFrame
from bt_companion.model import RobotState, VelocityCommand
from bt_companion.ros import diagnostics
from bt_companion.ros.diagnostics import ERROR, OK, STALE, WARN, failed_leaves, gate_stops, robot_state_level
from bt_companion.ros.typestore import deserialize, serialize


# -- the decision, from plain inputs --------------------------------------------------------
def test_accompanying_is_ok():
    state = robot_state_level(tree_status="RUNNING", command_zero=False)
    assert (state.level, state.state, state.message) == (OK, "accompanying", "accompanying")


def test_a_group_standing_still_is_no_stop():
    """A zero command alone (the group stands, so does the robot) is accompanying, not stopped."""
    assert robot_state_level(tree_status="RUNNING", command_zero=True).level == OK


def test_a_reasoner_fallback_warns_and_names_it():
    state = robot_state_level(tree_status="RUNNING", fallback="group: geometric (fallback: timeout); cell: fixed cell")
    assert (state.level, state.state) == (WARN, "fallback")
    assert state.message == "accompanying on a fallback: group: geometric (fallback: timeout); cell: fixed cell"


def test_a_fallback_branch_that_still_drives_warns_and_names_what_failed():
    state = robot_state_level(tree_status="RUNNING", failed=["TrackWithMPPICBF: stopped: goal unreachable"],
                              command_zero=False)
    assert (state.level, state.state) == (WARN, "fallback")
    assert state.message == "on a fallback branch after TrackWithMPPICBF: stopped: goal unreachable"


@pytest.mark.parametrize(("failed", "gate", "why"), [
    (["SensorsFresh: stale: 0.73 s old > 0.50 s"], ["stale: scan is 0.73 s old (limit 0.5 s)"],
     "SensorsFresh: stale: 0.73 s old > 0.50 s; gate: stale: scan is 0.73 s old (limit 0.5 s)"),
    (["IdentifyGroup: group lost (none of the frozen [1, 2] is tracked)"], [],
     "IdentifyGroup: group lost (none of the frozen [1, 2] is tracked)"),
    (["TrackWithMPPICBF: stopped: no admissible command satisfies the CBF"], [],
     "TrackWithMPPICBF: stopped: no admissible command satisfies the CBF"),
    ([], ["timeout: no command for 0.62 s (limit 0.5 s)"], "gate: timeout: no command for 0.62 s (limit 0.5 s)"),
])
def test_stopped_is_an_error_that_names_why(failed, gate, why):
    state = robot_state_level(tree_status="SUCCESS", failed=failed, gate_stops=gate, command_zero=True)
    assert (state.level, state.state, state.message) == (ERROR, "stopped", f"stopped: {why}")


def test_a_failed_tree_is_an_error_and_not_started_is_stale():
    state = robot_state_level(tree_status="FAILURE", failed=["FollowNearest: nobody to follow"])
    assert (state.level, state.message) == (ERROR, "tree failed: FollowNearest: nobody to follow")
    assert robot_state_level(tree_status="INVALID").level == STALE


def test_fallback_in_force_names_the_questions_on_a_fallback():
    assert diagnostics.fallback_in_force(None, None) == "none"
    stats = {"fallback": {"group": True}, "sources": {"group": "geometric (fallback: transport)"}}
    assert diagnostics.fallback_in_force(stats, "fixed") == "group: geometric (fallback: transport); cell: fixed cell"


# -- where the inputs come from -------------------------------------------------------------
def _node(name, status, feedback="", children=()):
    return SimpleNamespace(name=name, status=SimpleNamespace(value=status), feedback_message=feedback,
                           children=list(children))


def test_failed_leaves_follow_only_the_branches_that_failed():
    tree = _node("Root", "SUCCESS", children=[
        _node("Accompany", "FAILURE", children=[
            _node("ReadSensors", "SUCCESS"),
            _node("SensorsFresh", "FAILURE", "stale: 0.73 s old > 0.50 s"),
            _node("DetectPeople", "INVALID"),
        ]),
        _node("Stop", "SUCCESS", "stopped: stale data"),
    ])
    assert failed_leaves(tree) == ["SensorsFresh: stale: 0.73 s old > 0.50 s"]
    # a fallback inside a branch that still runs (SelectCell failed, FixedCell drives) is not a stop
    running = _node("Root", "RUNNING", children=[_node("Accompany", "RUNNING", children=[
        _node("ChooseCell", "SUCCESS", children=[_node("SelectCell", "FAILURE", "no cell"),
                                                 _node("FixedCell", "SUCCESS")])])])
    assert failed_leaves(running) == []
    assert failed_leaves(_node("Lone", "FAILURE", "nothing")) == ["Lone: nothing"]


def test_failed_leaves_of_a_ticked_py_trees_tree():
    class Fails(py_trees.behaviour.Behaviour):
        def update(self):
            self.feedback_message = "group lost (none of the frozen [3] is tracked)"
            return Status.FAILURE

    seq = py_trees.composites.Sequence("Accompany", memory=False,
                                       children=[py_trees.behaviours.Success("ReadSensors"), Fails("IdentifyGroup")])
    root = py_trees.composites.Selector("Root", memory=False, children=[seq, py_trees.behaviours.Success("Stop")])
    root.tick_once()
    assert failed_leaves(root) == ["IdentifyGroup: group lost (none of the frozen [3] is tracked)"]


def test_gate_stops_are_the_zeroing_rules_on_the_command_in_force():
    gate = CommandGate()
    robot = RobotState(t=8.0, x=0.0, y=0.0, yaw=0.0)
    gate.observe(SensorFrame(t=10.0, robot=robot, points=np.zeros((0, 3)), points_t=10.0), now=10.0)
    gate.filter(VelocityCommand(0.5, 0.0, 0.0), now=10.0)
    assert gate_stops(gate) == ["stale: odometry is 2.00 s old (limit 0.5 s)"]
    fresh = RobotState(t=10.1, x=0.0, y=0.0, yaw=0.0)
    gate.observe(SensorFrame(t=10.1, robot=fresh, points=np.zeros((0, 3)), points_t=10.1), now=10.1)
    gate.filter(VelocityCommand(0.1, 0.0, 0.0), now=10.1)
    assert not gate.last_sent.is_zero() and gate_stops(gate) == []  # moving: the gate stopped nothing


# -- the whole message, from a Runtime behind the gate ---------------------------------------
TREE = """
format: bt_companion/1
main: Main
trees:
  Main:
    root:
      type: Selector
      memory: false
      children:
        - type: Sequence
          name: Follow
          memory: false
          children:
            - {type: ReadSensors, out: {frame: "{frame}", robot: "{robot}"}}
            - {type: FreshData, name: SensorsFresh, params: {max_age_s: 0.5, stamp_field: stamp},
               in: {value: "{frame}"}}
            - {type: DetectPeople, in: {frame: "{frame}"}, out: {tracks: "{tracks}"}}
            - {type: FollowNearest, in: {tracks: "{tracks}", robot: "{robot}"}}
        - {type: Stop, params: {reason: stale data}}
"""


class _Robot:
    """A RobotIO whose data stops at t = 1 s: the odometry and the (empty) scan keep their last stamps."""

    def __init__(self, clock: ManualClock) -> None:
        self.clock = clock
        self.sent: list[VelocityCommand] = []

    def read(self) -> SensorFrame:
        now = self.clock.now()
        t = min(now, 1.0)
        return SensorFrame(t=now, robot=RobotState(t=t, x=0.0, y=0.0, yaw=0.0), points=np.zeros((0, 3), np.float32),
                           points_t=t, mode="ros")

    def command(self, cmd: VelocityCommand) -> None:
        self.sent.append(cmd)


def test_diagnostics_message_of_a_runtime_round_trips_and_reports_the_stop(write_yaml):
    from bt_companion.tree import Context, Runtime, load_tree

    clock = ManualClock(0.0)
    io = gate_io(_Robot(clock), {}, clock)
    runtime = Runtime(tree=load_tree(write_yaml("t.yaml", TREE)), context=Context(io=io, clock=clock), rate_hz=10.0)
    runtime.post_tick.append(io.post_tick)
    try:
        runtime.tick_once()  # fresh data, nobody in view: FollowNearest fails, Stop holds the robot
        msg = diagnostics.diagnostics_message(clock.now(), runtime, io, {"reasoner": "vlm", "scan_age_s": 0.0})
        status = msg.status[0]
        assert (status.level, status.name, status.hardware_id) == (ERROR, diagnostics.NAME, diagnostics.HARDWARE_ID)
        assert status.message == "tree Main: stopped: FollowNearest: nobody to follow"
        clock.advance(1.8)  # the data stopped at 1 s: 0.8 s old now
        runtime.tick_once()
        msg = diagnostics.diagnostics_message(clock.now(), runtime, io, {"scan_age_s": 0.8, "odometry_age_s": None})
        back = deserialize(serialize(msg, diagnostics.TYPE), diagnostics.TYPE)  # as the wire and a bag carry it
    finally:
        runtime.shutdown()
    status = back.status[0]
    values = {kv.key: kv.value for kv in status.values}
    assert status.level == ERROR and values["state"] == "stopped"
    assert status.message == ("tree Main: stopped: SensorsFresh: stale: 0.80 s old > 0.50 s; "
                              "gate: stale: odometry is 0.80 s old (limit 0.5 s)")
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == (1, 800_000_000)
    assert values["tip"] == "Stop" and values["command"] == "0.000 0.000 0.000"
    assert values["scan_age_s"] == "0.800" and values["odometry_age_s"] == "none"
    assert values["ticks"] == "2" and values["rate_hz"] == "10" and values["fallback"] == "none"
    assert "stale=" in values["gate_rules"]
