"""Fail safe: on every way out, the node's last word on `cmd_vel` is zero, over real DDS.

The issue: Ctrl-C or SIGTERM left the robot driving (rclpy shut its context down before the
final zero, which raised ``RCLError: publisher's context is invalid``; exit 1 with a
traceback). Each test starts the installed `companion` as a subprocess, plays the robot
(``FakeRobot``: odometry and the cloud of a person ahead, so the tree drives), and ends the
node one way: SIGINT, SIGTERM, an exception in a tick (a skill from a separately installed
package that raises on demand), a tree that fails to load after the publisher exists, and a
signal during startup. Each asserts what reached the wire: a zero after the last non-zero
command; and the exit: 0 and no traceback on a signal, 1 and a one-line error for a bug, 2
and a one-line error for bad input.
"""

from __future__ import annotations

import signal
import textwrap
import time

import pytest
from plugin_helpers import make_plugin_package, pip_install_into
from test_ros_node import (
    PHASE_TIMEOUT_S,
    TREE,
    FakeRobot,
    domain_id,
    driving,
    is_zero,
    node_env,
    start_node,
    stop_node,
)

pytestmark = pytest.mark.slow

rclpy = pytest.importorskip("rclpy")
from rclpy.qos import qos_profile_sensor_data  # noqa: E402

EXPLODE = textwrap.dedent('''
    from pathlib import Path

    from py_trees.common import Status
    from bt_companion.tree.skill import Param, Skill

    class Explode(Skill):
        """Raise on the first tick after the trigger file appears: a bug in a tick, on demand."""
        INPUT_PORTS = {}
        OUTPUT_PORTS = {}
        PARAMETERS = {"trigger": Param(str, default="", description="the file whose appearance makes a tick raise")}

        def update(self):
            if Path(self.params.trigger).exists():
                raise RuntimeError("exploded on purpose")
            return Status.SUCCESS
''')


def last_nonzero_then_zero(robot: FakeRobot) -> None:
    """The robot was driving, and a zero came after the last non-zero command (and is the last word)."""
    twists = robot.twists
    last_moving = max((k for k, t in enumerate(twists) if not is_zero(t)), default=None)
    assert last_moving is not None, "the node never drove"
    assert any(is_zero(t) for t in twists[last_moving + 1:]), f"no zero after the last non-zero {twists[last_moving]}"
    assert is_zero(twists[-1])


@pytest.mark.parametrize(("sig", "slot"), [(signal.SIGINT, 2), (signal.SIGTERM, 3)], ids=["SIGINT", "SIGTERM"])
def test_a_signal_sends_zero_and_exits_0_without_a_traceback(sig, slot, write_yaml, tmp_path):
    tree = write_yaml("drive.yaml", TREE)
    domain = domain_id(slot)
    proc = start_node(domain, f"tree:={tree}", f"decisions:={tmp_path / 'd.jsonl'}")
    # best-effort odometry, as many drivers publish it: the node must drive on it
    robot = FakeRobot(domain, odom_qos=qos_profile_sensor_data)
    try:
        robot.play(proc, with_cloud=True, until=lambda: driving(robot), what="driving toward the person")
        proc.send_signal(sig)
        code = robot.wait_exit(proc)  # the clouds go on: the tree would keep driving if it were not stopped
    finally:
        robot.close()
        _out, err = stop_node(proc)
    assert code == 0, err
    assert "Traceback" not in err and "RCLError" not in err, err
    last_nonzero_then_zero(robot)
    assert f"{sig.name}: stopped, zero velocity sent" in err


@pytest.fixture(scope="module")
def explode_site(tmp_path_factory):
    root = tmp_path_factory.mktemp("explode_plugin")
    site = root / "site"
    pip_install_into(make_plugin_package(root, "bt-explode-skill", "bt_explode", EXPLODE, "bt_companion.skills",
                                         "Explode", "Explode"), site)
    return site


def test_an_exception_in_a_tick_sends_zero_and_exits_1_naming_it(explode_site, write_yaml, tmp_path):
    trigger = tmp_path / "boom"
    tree = write_yaml("explode.yaml", TREE.replace(
        "          children:\n            - {type: ReadSensors",
        f"          children:\n            - {{type: Explode, params: {{trigger: '{trigger}'}}}}\n"
        "            - {type: ReadSensors", 1))
    assert "Explode" in tree.read_text()
    domain = domain_id(4)
    proc = start_node(domain, f"tree:={tree}", f"decisions:={tmp_path / 'd.jsonl'}",
                      env=node_env(domain, PYTHONPATH=str(explode_site)))
    robot = FakeRobot(domain)
    try:
        robot.play(proc, with_cloud=True, until=lambda: driving(robot), what="driving toward the person")
        trigger.touch()
        code = robot.wait_exit(proc)
    finally:
        robot.close()
        _out, err = stop_node(proc)
    assert code == 1, err
    last_nonzero_then_zero(robot)
    assert err.strip().splitlines()[-1] == "error: RuntimeError: exploded on purpose (zero velocity sent)", err
    assert "Traceback" in err  # a bug: the developer gets the trace, above the one-line summary


def test_a_tree_that_fails_to_load_sends_zero_and_exits_2_in_one_line():
    domain = domain_id(5)
    robot = FakeRobot(domain)  # listening before the node starts, as a base would be
    try:
        proc = start_node(domain, "tree:=no_such_tree")
        code = robot.wait_exit(proc, with_cloud=False)
    finally:
        robot.close()
        _out, err = stop_node(proc)
    assert code == 2
    assert err.startswith("error: no tree file 'no_such_tree'") and len(err.strip().splitlines()) == 1, err
    assert robot.twists and all(is_zero(t) for t in robot.twists), robot.twists


def test_a_signal_during_startup_exits_0_without_a_traceback(tmp_path):
    """SIGTERM while the node still loads the companion tree (torch, MPPI): no traceback, exit 0, a zero."""
    domain = domain_id(6)
    robot = FakeRobot(domain)
    try:
        proc = start_node(domain, "tree:=companion", f"decisions:={tmp_path / 'd.jsonl'}")
        # the publisher is made before the tree is read: wait until the node is on the graph, then signal
        deadline = time.monotonic() + PHASE_TIMEOUT_S
        while robot.node.count_publishers("cmd_vel") == 0:
            assert time.monotonic() < deadline and proc.poll() is None, "the node never made its cmd_vel publisher"
            robot.executor.spin_once(timeout_sec=0.01)
        proc.send_signal(signal.SIGTERM)
        code = robot.wait_exit(proc, with_cloud=False)
    finally:
        robot.close()
        _out, err = stop_node(proc)
    assert code == 0 and "Traceback" not in err, err
    assert robot.twists and all(is_zero(t) for t in robot.twists), robot.twists
