"""The runtime: rate on an injectable clock, timing stats, and a shutdown that always happens."""

from __future__ import annotations

import pytest
from py_trees.common import Status
from skills_for_tests import FakeRobot, Lifecycle, registry_with_test_skills

from bt_companion.model import VelocityCommand
from bt_companion.tree import Context, ManualClock, Runtime, load_tree

HEADER = "format: bt_companion/1\nmain: Main\n"


@pytest.fixture
def registry():
    return registry_with_test_skills()


def test_runs_at_rate_on_manual_clock(write_yaml, registry):
    path = write_yaml("t.yaml", HEADER + "trees:\n  Main:\n    root: {type: Produce, out: {value: '{v}'}}\n")
    clock = ManualClock()
    runtime = Runtime(tree=load_tree(path, registry=registry), context=Context(io=None, clock=clock), rate_hz=20)
    stats = runtime.run(duration_s=2.0)
    assert stats.ticks == 40
    assert clock.now() == pytest.approx(2.0)
    assert stats.tick_ms_p50 >= 0.0 and stats.tick_ms_p95 >= stats.tick_ms_p50


def test_overruns_counted_against_the_period(write_yaml, registry):
    path = write_yaml("t.yaml", HEADER + "trees:\n  Main:\n    root: {type: Produce, out: {value: '{v}'}}\n")
    fake_time = iter([0.0, 0.5, 1.0, 1.01, 2.0, 2.2])  # tick durations 0.5 s, 0.01 s, 0.2 s
    runtime = Runtime(tree=load_tree(path, registry=registry), context=Context(io=None, clock=ManualClock()),
                      rate_hz=10, timer=lambda: next(fake_time))
    stats = runtime.run(max_ticks=3)
    assert stats.ticks == 3
    assert stats.overruns == 2
    assert stats.tick_ms_max == pytest.approx(500.0)


def test_shutdown_terminates_running_behaviours_after_a_failing_tick(write_yaml, registry):
    Lifecycle.calls.clear()
    path = write_yaml("t.yaml", HEADER + """trees:
  Main:
    root:
      type: Parallel
      policy: SuccessOnAll
      children:
        - {type: Lifecycle, name: runner, params: {mode: running}}
        - {type: Lifecycle, name: bomb, params: {mode: raise}}
""")
    runtime = Runtime(tree=load_tree(path, registry=registry), context=Context(io=None, clock=ManualClock()))
    with pytest.raises(RuntimeError, match="boom in update"):
        runtime.run(duration_s=5.0)
    assert ("runner", "terminate:INVALID") in Lifecycle.calls
    assert ("runner", "shutdown") in Lifecycle.calls
    assert ("bomb", "shutdown") in Lifecycle.calls


def test_stop_skill_commands_zero_and_timeout_uses_run_clock(write_yaml, registry):
    path = write_yaml("t.yaml", HEADER + """trees:
  Main:
    root:
      type: Selector
      children:
        - {type: Timeout, duration: 1.0, child: {type: Lifecycle, params: {mode: running}}}
        - {type: Stop, params: {reason: timed out}}
""")
    clock = ManualClock()
    robot = FakeRobot(clock)
    runtime = Runtime(tree=load_tree(path, registry=registry), context=Context(io=robot, clock=clock), rate_hz=10)
    for _ in range(10):  # 0.0 .. 0.9 s: the child is still within its timeout
        assert runtime.tick_once() == Status.RUNNING
        clock.advance(0.1)
    assert robot.commands == []
    clock.advance(0.05)
    assert runtime.tick_once() == Status.SUCCESS  # timed out -> Stop
    assert robot.commands == [VelocityCommand(0.0, 0.0, 0.0)]
    runtime.shutdown()


def test_fresh_data_and_wait_for_fresh_data(write_yaml, registry):
    path = write_yaml("t.yaml", HEADER + """trees:
  Main:
    root:
      type: Sequence
      memory: true
      children:
        - {type: ReadSensors, out: {frame: "{frame}"}}
        - {type: FreshData, params: {max_age_s: 0.5}, in: {value: "{frame}"}}
        - {type: WaitForFreshData, params: {max_age_s: 0.2, timeout_s: 1.0}, in: {value: "{held}"}}
""")
    clock = ManualClock(10.0)
    robot = FakeRobot(clock)
    tree = load_tree(path, registry=registry)
    runtime = Runtime(tree=tree, context=Context(io=robot, clock=clock))
    # '{held}' never written: wait keeps running, then times out after 1 s
    assert runtime.tick_once() == Status.RUNNING
    clock.advance(0.6)
    assert runtime.tick_once() == Status.RUNNING
    clock.advance(0.6)
    assert runtime.tick_once() == Status.FAILURE
    runtime.shutdown()


def test_fresh_data_judges_the_stamp(write_yaml, registry):
    from bt_companion.io import SensorFrame
    from bt_companion.model import RobotState
    from bt_companion.skills.conditions import FreshData

    clock = ManualClock(5.0)
    node = FreshData(name="fresh", max_age_s=0.5)
    node.setup_ports(port_remappings={"value": "/frame"})
    node.setup(context=Context(io=None, clock=clock))
    import py_trees
    writer = py_trees.blackboard.Client(name="w")
    writer.register_key("/frame", access=py_trees.common.Access.WRITE)
    assert node.update() == Status.FAILURE and node.feedback_message == "no data"
    writer.set("/frame", SensorFrame(t=4.8, robot=RobotState(t=4.8, x=0, y=0, yaw=0)))
    assert node.update() == Status.SUCCESS
    clock.advance(0.31)
    assert node.update() == Status.FAILURE and "stale" in node.feedback_message


def test_tick_times_do_not_drift(write_yaml, registry):
    path = write_yaml("t.yaml", HEADER + "trees:\n  Main:\n    root: {type: Produce, out: {value: '{v}'}}\n")
    clock = ManualClock()
    seen: list[float] = []
    runtime = Runtime(tree=load_tree(path, registry=registry), context=Context(io=None, clock=clock), rate_hz=10)
    runtime.post_tick.append(lambda rt: seen.append(clock.now()))
    runtime.run(duration_s=5.0)
    assert len(seen) == 50
    assert seen[30] == 3.0  # exactly, not 2.9999999999999996
