"""The ROS node for real: a subprocess `companion` ticks a tree on ROS time over DDS.

The test process plays the robot: it publishes odometry and a LiDAR cloud of one person
standing 3 m ahead, and listens to `cmd_vel` and `/diagnostics`. The tree detects the
person and follows them, so the commands must drive forward, toward the person; once the
clouds stop (stale data) the tree's Stop fallback must bring the command to zero. A
unique ROS_DOMAIN_ID keeps parallel runs apart. Nothing is timed against the wall clock:
each phase waits (generously) for the outcome it needs. Ctrl-C ends the node cleanly.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bt_companion.decisions import read_decisions

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import Twist  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import PointCloud2, PointField  # noqa: E402

from bt_companion.perception.synthetic import cast, person  # noqa: E402

pytestmark = pytest.mark.slow

BIN = Path(sys.executable).parent
PERSON_X_M = 3.0
PHASE_TIMEOUT_S = 40.0  # per phase, wall clock: a loaded machine may be slow, never this slow
NODE_DURATION_S = 120.0  # a safety net: the test ends the node with Ctrl-C (SIGINT) when done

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
          memory: false
          children:
            - {type: ReadSensors, out: {frame: "{frame}", robot: "{robot}"}}
            - {type: FreshData, params: {max_age_s: 0.5, stamp_field: stamp}, in: {value: "{frame}"}}
            - {type: DetectPeople, params: {birth_hits: 2}, in: {frame: "{frame}"}, out: {tracks: "{tracks}"}}
            - {type: FollowNearest, in: {tracks: "{tracks}", robot: "{robot}"}}
        - {type: Stop, params: {reason: stale data}}
"""


def _person_cloud() -> PointCloud2:
    """The sensor-frame cloud of one person PERSON_X_M ahead (ground returns left out)."""
    pts = cast(person(PERSON_X_M, 0.0), sensor_z_m=0.4)
    pts = np.ascontiguousarray(pts[pts[:, 2] > -0.3], dtype="<f4")
    msg = PointCloud2()
    msg.height, msg.width = 1, len(pts)
    msg.fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1) for i, n in enumerate("xyz")]
    msg.is_bigendian = False
    msg.point_step = 12
    msg.row_step = 12 * len(pts)
    msg.data = pts.tobytes()
    msg.is_dense = True
    return msg


def _is_zero(t: Twist) -> bool:
    return t.linear.x == 0.0 and t.linear.y == 0.0 and t.angular.z == 0.0


def test_node_follows_a_person_over_dds_and_stops_on_stale_data(write_yaml, tmp_path):
    tree = write_yaml("node_tree.yaml", TREE)
    log = tmp_path / "ros_decisions.jsonl"
    domain = str(100 + os.getpid() % 100)
    env = {**os.environ, "ROS_DOMAIN_ID": domain, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    proc = subprocess.Popen([str(BIN / "companion"), "--duration-s", str(NODE_DURATION_S), "--ros-args",
                             "-p", f"tree:={tree}", "-p", "rate_hz:=10.0", "-p", f"decisions:={log}"],
                            env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    os.environ["ROS_DOMAIN_ID"] = domain
    context = rclpy.context.Context()
    rclpy.init(context=context)
    cloud = _person_cloud()
    try:
        node = rclpy.create_node("fake_robot", context=context)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        twists: list[Twist] = []
        diags: list[DiagnosticArray] = []
        node.create_subscription(Twist, "cmd_vel", twists.append, 10)
        node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
        odom_pub = node.create_publisher(Odometry, "odom", 10)
        cloud_pub = node.create_publisher(PointCloud2, "points", qos_profile_sensor_data)

        def play_robot(*, with_cloud: bool, until, what: str) -> None:
            """Publish odometry (and the cloud) at ~10 Hz until ``until()`` holds."""
            deadline = time.monotonic() + PHASE_TIMEOUT_S
            next_pub = 0.0
            while not until():
                if time.monotonic() > deadline or proc.poll() is not None:
                    out = proc.stdout.read() if proc.poll() is not None else "(node still running)"
                    pytest.fail(f"{what}: not seen after {len(twists)} cmd_vel messages; node output:\n{out}")
                if time.monotonic() >= next_pub:
                    next_pub = time.monotonic() + 0.1
                    stamp = node.get_clock().now().to_msg()
                    odom = Odometry()
                    odom.header.stamp = stamp
                    odom.pose.pose.orientation.w = 1.0
                    odom_pub.publish(odom)
                    if with_cloud:
                        cloud.header.stamp = stamp
                        cloud_pub.publish(cloud)
                executor.spin_once(timeout_sec=0.02)

        # Phase 1: fresh odometry and clouds -> the tree follows the person ahead.
        def driving(n: int = 3) -> bool:
            tail = twists[-n:]
            return len(tail) == n and all(t.linear.x > 0.5 for t in tail)

        play_robot(with_cloud=True, until=driving, what="3 driving commands in a row toward the person")
        for t in twists[-3:]:
            # toward the person straight ahead: forward, hardly sideways, hardly turning
            assert t.linear.x <= 1.5 + 1e-6 and abs(t.linear.y) < 0.2 * t.linear.x and abs(t.angular.z) < 0.3

        # Phase 2: the clouds stop (odometry goes on) -> stale frame -> Stop sends zero.
        n_driving = len(twists)

        def stopped(n: int = 3) -> bool:
            later = twists[n_driving:]
            first_zero = next((k for k, t in enumerate(later) if _is_zero(t)), None)
            return first_zero is not None and len(later) >= first_zero + n and all(
                _is_zero(t) for t in later[first_zero:first_zero + n])

        play_robot(with_cloud=False, until=stopped, what="3 zero commands in a row once the clouds stop")
        play_robot(with_cloud=False, until=lambda: bool(diags), what="a diagnostics message")
        assert diags[-1].status[0].name == "bt_companion: tree"
        keys = {kv.key for kv in diags[-1].status[0].values}
        assert {"tick_ms_p50", "tick_ms_p95", "overruns", "fallback"} <= keys

        # Phase 3: clouds again -> driving; then SIGTERM -> the last command on the wire is zero, exit 0.
        play_robot(with_cloud=True, until=driving, what="driving again once the clouds come back")
        proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + PHASE_TIMEOUT_S
        while proc.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        for _ in range(25):  # the last messages may still be on their way
            executor.spin_once(timeout_sec=0.02)
        assert proc.poll() == 0, "SIGTERM: the node did not exit 0"
        assert _is_zero(twists[-1]), f"SIGTERM left the robot driving: last cmd_vel {twists[-1]}"
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
        os.environ.pop("ROS_DOMAIN_ID", None)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    out = proc.stdout.read()
    assert proc.returncode == 0 and "Traceback" not in out, out
    # the ROS run kept its decision log: the header, and the stop when the clouds went stale
    entries = read_decisions(log)
    assert entries[0]["kind"] == "episode" and entries[0]["ros"] is True
    assert any(e["kind"] == "stop" for e in entries) or any(e["kind"] == "gate" and e["rule"] == "stale"
                                                            for e in entries)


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
