"""The ROS node for real: a subprocess `companion` ticks a tree on ROS time over DDS.

The test process plays the robot: it publishes odometry and a point cloud and listens
to `cmd_vel` and `/diagnostics`. A unique ROS_DOMAIN_ID keeps parallel runs apart.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import Twist  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402

BIN = Path(sys.executable).parent

TREE = """
format: bt_companion/1
main: Main
trees:
  Main:
    root:
      type: Selector
      children:
        - type: Sequence
          children:
            - {type: ReadSensors, out: {frame: "{frame}", robot: "{robot}"}}
            - {type: FreshData, params: {max_age_s: 0.5}, in: {value: "{robot}"}}
            - {type: Stop, params: {reason: odometry fresh}}
        - {type: Stop, params: {reason: no odometry}}
"""


def test_node_ticks_tree_and_publishes_cmd_vel_and_diagnostics(write_yaml):
    tree = write_yaml("node_tree.yaml", TREE)
    domain = str(100 + os.getpid() % 100)
    env = {**os.environ, "ROS_DOMAIN_ID": domain, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    proc = subprocess.Popen([str(BIN / "companion"), "--duration-s", "8", "--ros-args", "-p", f"tree:={tree}",
                             "-p", "rate_hz:=10.0"], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    os.environ["ROS_DOMAIN_ID"] = domain
    context = rclpy.context.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("fake_robot", context=context)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        twists: list[Twist] = []
        diags: list[DiagnosticArray] = []
        node.create_subscription(Twist, "cmd_vel", twists.append, 10)
        node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
        odom_pub = node.create_publisher(Odometry, "odom", 10)
        deadline = time.monotonic() + 25
        while time.monotonic() < deadline and (len(twists) < 5 or not diags):
            msg = Odometry()
            msg.header.stamp = node.get_clock().now().to_msg()
            msg.pose.pose.orientation.w = 1.0
            odom_pub.publish(msg)
            executor.spin_once(timeout_sec=0.05)
        assert len(twists) >= 5, proc.stdout.read() if proc.poll() is not None else "no cmd_vel received"
        assert all(t.linear.x == 0.0 and t.linear.y == 0.0 and t.angular.z == 0.0 for t in twists)
        assert diags and diags[-1].status[0].name == "bt_companion: tree"
        keys = {kv.key for kv in diags[-1].status[0].values}
        assert {"tick_ms_p50", "tick_ms_p95", "overruns", "fallback"} <= keys
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
        os.environ.pop("ROS_DOMAIN_ID", None)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
    assert proc.returncode == 0, proc.stdout.read()


@pytest.mark.parametrize(("param", "expected"), [
    ("rate_hz:=abc", "error: ROS parameter: Trying to set parameter 'rate_hz' to 'abc'"),
    ("rate_hz:=0.0", "error: rate_hz must be a positive number, got 0.0"),
    ("tree:=no_such_tree", "error: no tree file 'no_such_tree'"),
])
def test_bad_parameters_are_one_line_errors(param, expected):
    env = {**os.environ, "ROS_DOMAIN_ID": str(150 + os.getpid() % 50), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    out = subprocess.run([str(BIN / "companion"), "--duration-s", "1", "--ros-args", "-p", param], env=env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert out.stderr.startswith(expected) and "Traceback" not in out.stderr
