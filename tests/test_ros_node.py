"""The ROS node for real: a subprocess `companion` ticks a tree on ROS time over DDS.

The test process plays the robot (:class:`FakeRobot`, shared with test_ros_shutdown and
test_ros_params): it publishes odometry and a LiDAR cloud of one person standing 3 m ahead,
and listens to `cmd_vel` and `/diagnostics`. The tree detects the person and follows them,
so the commands must drive forward, toward the person; once the clouds stop (stale data)
the tree's Stop fallback must bring the command to zero, and the diagnostics must say so at
ERROR. A unique ROS_DOMAIN_ID (:func:`domain_id`) keeps parallel runs apart. Nothing is timed
against the wall clock: each phase waits (generously) for the outcome it needs.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bt_companion.decisions import read_decisions

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import Twist, TwistStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import PointCloud2, PointField  # noqa: E402

from bt_companion.perception.synthetic import cast, person  # noqa: E402

pytestmark = pytest.mark.slow

BIN = Path(sys.executable).parent
PERSON_X_M = 3.0
PERSON_SPEED_MPS = 0.8  # the person walks on along x, and the robot follows
PHASE_TIMEOUT_S = 40.0  # per phase, wall clock: a loaded machine may be slow, never this slow
NODE_DURATION_S = 120.0  # a safety net: the tests end the node with a signal when done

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
            - {type: DetectPeople, params: {birth_hits: 2}, in: {frame: "{frame}"}, out: {tracks: "{tracks}"}}
            - {type: FollowNearest, in: {tracks: "{tracks}", robot: "{robot}"}}
        - {type: Stop, params: {reason: stale data}}
"""


def domain_id(slot: int) -> int:
    """A ROS_DOMAIN_ID for one test: this process's own band of ten (by pid), ``slot`` within it.

    Each DDS test in this suite has its own slot (0-9), so the tests of one run never hear each
    other, and two runs at once (two checkouts) most likely land in different bands.
    """
    assert 0 <= slot < 10
    return 10 + (os.getpid() % 20) * 10 + slot


def node_env(domain: int, **extra: str) -> dict[str, str]:
    return {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", **extra}


def start_node(domain: int, *ros_args: str, duration_s: float = NODE_DURATION_S,
               env: dict[str, str] | None = None, params_file: Path | None = None) -> subprocess.Popen[str]:
    """The installed `companion` executable with ``--ros-args`` ``ros_args`` (each a ``name:=value``).

    ``params_file`` comes first, so the ``ros_args`` override it.
    """
    cmd = [str(BIN / "companion"), "--duration-s", str(duration_s), "--ros-args"]
    if params_file is not None:
        cmd += ["--params-file", str(params_file)]
    for arg in ros_args:
        cmd += ["-p", arg]
    return subprocess.Popen(cmd, env=env or node_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def person_cloud(x: float = PERSON_X_M, y: float = 0.0, yaw: float = 0.0) -> PointCloud2:
    """The sensor-frame cloud of one person at (x, y) in the sensor's frame, facing ``yaw`` (ground left out)."""
    pts = cast(person(x, y, yaw), sensor_z_m=0.4)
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


def is_zero(t: Twist) -> bool:
    return t.linear.x == 0.0 and t.linear.y == 0.0 and t.angular.z == 0.0


class FakeRobot:
    """The test process as the robot: odometry (and a person's cloud) out at ~10 Hz; cmd_vel and /diagnostics in.

    A kinematic base: its odometry integrates the last command, so the pose moves when the
    node drives (the gate stops a robot whose odometry stays frozen while it is told to move).
    The person starts PERSON_X_M ahead and walks on along x at PERSON_SPEED_MPS; the cloud is
    cast where they are, seen from where the robot is. Its own rclpy context on ``domain``.
    ``odom_qos`` is the odometry publisher's QoS (a depth: reliable; ``qos_profile_sensor_data``:
    best effort, as many drivers publish). With ``stamped`` it listens for TwistStamped and
    keeps ``stamps`` (the node's ROS time of each).
    """

    def __init__(self, domain: int, *, odom_qos: Any = 10, stamped: bool = False) -> None:
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("fake_robot", context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.twists: list[Twist] = []
        self.stamps: list[float] = []
        self.frame_ids: list[str] = []
        self.diags: list[DiagnosticArray] = []
        if stamped:
            self.node.create_subscription(TwistStamped, "cmd_vel", self._on_stamped, 50)
        else:
            self.node.create_subscription(Twist, "cmd_vel", self.twists.append, 50)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diags.append, 10)
        self.odom_pub = self.node.create_publisher(Odometry, "odom", odom_qos)
        self.cloud_pub = self.node.create_publisher(PointCloud2, "points", qos_profile_sensor_data)
        self.pose = [0.0, 0.0, 0.0]  # x, y, yaw in odom
        self._last_pub: float | None = None
        self._t0: float | None = None

    def _on_stamped(self, msg: TwistStamped) -> None:
        self.twists.append(msg.twist)
        self.stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
        self.frame_ids.append(msg.header.frame_id)

    def publish(self, *, with_cloud: bool) -> None:
        now = self.node.get_clock().now()
        t = now.nanoseconds * 1e-9
        cmd = self.twists[-1] if self.twists else Twist()
        if self._last_pub is not None:  # drive as the last command says, for as long as it stood
            dt = min(t - self._last_pub, 0.5)
            x, y, yaw = self.pose
            c, s = math.cos(yaw), math.sin(yaw)
            self.pose = [x + (c * cmd.linear.x - s * cmd.linear.y) * dt, y + (s * cmd.linear.x + c * cmd.linear.y) * dt,
                         yaw + cmd.angular.z * dt]
        self._last_pub = t
        stamp = now.to_msg()
        odom = Odometry()
        odom.header.stamp = stamp
        odom.pose.pose.position.x, odom.pose.pose.position.y = self.pose[0], self.pose[1]
        half_yaw = self.pose[2] / 2
        odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = math.sin(half_yaw), math.cos(half_yaw)
        odom.twist.twist = cmd
        self.odom_pub.publish(odom)
        if with_cloud:
            if self._t0 is None:
                self._t0 = t
            x, y, yaw = self.pose
            dx, dy = PERSON_X_M + PERSON_SPEED_MPS * (t - self._t0) - x, -y
            c, s = math.cos(yaw), math.sin(yaw)
            cloud = person_cloud(c * dx + s * dy, -s * dx + c * dy, -yaw)
            cloud.header.stamp = stamp
            self.cloud_pub.publish(cloud)

    def play(self, proc: subprocess.Popen[str] | None, *, with_cloud: bool, until: Callable[[], bool], what: str,
             timeout_s: float = PHASE_TIMEOUT_S, tick: Callable[[], None] | None = None) -> None:
        """Publish odometry (and the cloud) at ~10 Hz until ``until()`` holds; fail naming ``what``.

        ``tick`` (when given) runs on every turn instead (the caller publishes what it wants).
        """
        deadline = time.monotonic() + timeout_s
        next_pub = 0.0
        while not until():
            if time.monotonic() > deadline or (proc is not None and proc.poll() is not None):
                out = node_output(proc) if proc is not None and proc.poll() is not None else "(node still running)"
                pytest.fail(f"{what}: not seen after {len(self.twists)} cmd_vel messages; node output:\n{out}")
            if tick is not None:
                tick()
            elif time.monotonic() >= next_pub:
                next_pub = time.monotonic() + 0.1
                self.publish(with_cloud=with_cloud)
            self.executor.spin_once(timeout_sec=0.002 if tick is not None else 0.02)

    def wait_exit(self, proc: subprocess.Popen[str], *, with_cloud: bool = True) -> int:
        """Keep playing until the node exits; then take in what is still on its way. The exit code."""
        deadline = time.monotonic() + PHASE_TIMEOUT_S
        while proc.poll() is None and time.monotonic() < deadline:
            self.publish(with_cloud=with_cloud)
            self.executor.spin_once(timeout_sec=0.02)
        self.drain()
        if proc.poll() is None:
            pytest.fail("the node did not exit")
        return proc.returncode

    def drain(self, turns: int = 25) -> None:
        for _ in range(turns):
            self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def node_output(proc: subprocess.Popen[str]) -> str:
    out, err = proc.communicate(timeout=60)
    return f"stdout:\n{out}\nstderr:\n{err}"


def stop_node(proc: subprocess.Popen[str]) -> tuple[str, str]:
    """Make sure the node is gone (SIGINT, then kill); its stdout and stderr."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()


def driving(robot: FakeRobot, n: int = 3) -> bool:
    """The last ``n`` commands drive forward (toward the person ahead)."""
    tail = robot.twists[-n:]
    return len(tail) == n and all(t.linear.x > 0.5 for t in tail)


def status_of(diag: DiagnosticArray) -> tuple[int, str, dict[str, str]]:
    s = diag.status[0]
    return int.from_bytes(s.level, "little") if isinstance(s.level, bytes) else int(s.level), s.message, {
        kv.key: kv.value for kv in s.values}


def test_node_follows_a_person_over_dds_and_stops_on_stale_data(write_yaml, tmp_path):
    tree = write_yaml("node_tree.yaml", TREE)
    log = tmp_path / "ros_decisions.jsonl"
    domain = domain_id(0)
    proc = start_node(domain, f"tree:={tree}", "rate_hz:=10.0", f"decisions:={log}")
    robot = FakeRobot(domain)
    try:
        # Phase 1: fresh odometry and clouds -> the tree follows the person ahead; diagnostics OK.
        robot.play(proc, with_cloud=True, until=lambda: driving(robot),
                   what="3 driving commands in a row toward the person")
        for t in robot.twists[-3:]:
            # after the person ahead, toward a point at their side: more forward than sideways, hardly turning
            assert t.linear.x <= 1.6 + 1e-6 and abs(t.linear.y) < t.linear.x and abs(t.angular.z) < 0.3
        assert robot.pose[0] > 0.1  # the base moved
        n_diags = len(robot.diags)
        robot.play(proc, with_cloud=True, until=lambda: len(robot.diags) > n_diags, what="diagnostics while following")
        level, message, values = status_of(robot.diags[-1])
        assert robot.diags[-1].status[0].name == "bt_companion: tree"
        assert (level, values["state"]) == (0, "accompanying"), message
        assert {"tick_ms_p50", "tick_ms_p95", "overruns", "fallback", "gate_interventions", "scan_age_s"} <= set(values)

        # Phase 2: the clouds stop (odometry goes on) -> stale frame -> Stop sends zero; diagnostics ERROR, why.
        n_driving = len(robot.twists)

        def stopped(n: int = 3) -> bool:
            later = robot.twists[n_driving:]
            first_zero = next((k for k, t in enumerate(later) if is_zero(t)), None)
            return first_zero is not None and len(later) >= first_zero + n and all(
                is_zero(t) for t in later[first_zero:first_zero + n])

        robot.play(proc, with_cloud=False, until=stopped, what="3 zero commands in a row once the clouds stop")
        n_diags = len(robot.diags)
        robot.play(proc, with_cloud=False, until=lambda: len(robot.diags) > n_diags, what="diagnostics when stopped")
        level, message, values = status_of(robot.diags[-1])
        assert (level, values["state"]) == (2, "stopped"), message
        assert "SensorsFresh: stale:" in message and "s old" in message, message  # why, with the age
        assert float(values["scan_age_s"]) > 0.5

        # Phase 3: clouds again -> driving; then SIGTERM -> the last command on the wire is zero, exit 0.
        robot.play(proc, with_cloud=True, until=lambda: driving(robot), what="driving again once the clouds come back")
        proc.send_signal(signal.SIGTERM)
        assert robot.wait_exit(proc) == 0, "SIGTERM: the node did not exit 0"
        assert is_zero(robot.twists[-1]), f"SIGTERM left the robot driving: last cmd_vel {robot.twists[-1]}"
    finally:
        robot.close()
        _out, err = stop_node(proc)
    assert proc.returncode == 0 and "Traceback" not in err, err
    # the ROS run kept its decision log: the header, and the stop when the clouds went stale
    entries = read_decisions(log)
    assert entries[0]["kind"] == "episode" and entries[0]["ros"] is True
    assert any(e["kind"] == "stop" for e in entries) or any(e["kind"] == "gate" and e["rule"] == "stale"
                                                            for e in entries)


@pytest.mark.parametrize(("param", "expected"), [
    ("rate_hz:=abc", "error: ROS parameter: Trying to set parameter 'rate_hz' to 'abc'"),
    ("rate_hz:=10", "error: ROS parameter: Trying to set parameter 'rate_hz' to '10' of type 'INTEGER'"),
    ("rate_hz:=0.0", "error: ROS parameter: Invalid parameter value (0.0) for parameter. Reason: Parameter rate_hz "
                     "out of range Min: 1.0, Max: 100.0"),
    ("rate_hz:=1.5", "error: ROS parameter: rate_hz 1.5 ticks every 0.667 s, not within the safety "
                     "command_timeout_s (0.5 s)"),
    ("sensor_z:=-1.0", "error: ROS parameter: Invalid parameter value (-1.0) for parameter. Reason: Parameter "
                       "sensor_z out of range"),
    ("tree:=no_such_tree", "error: no tree file 'no_such_tree'"),
    ("reasoner:=cloud", "error: reasoner 'cloud' is not a profile of the run config (none given); profiles: none "
                        "(or 'offline', the geometric reasoner)"),
])
def test_bad_parameters_are_one_line_errors(param, expected):
    out = subprocess.run([str(BIN / "companion"), "--duration-s", "1", "--ros-args", "-p", param],
                         env=node_env(domain_id(1)), capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out.stderr
    assert out.stderr.startswith(expected) and "Traceback" not in out.stderr, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr
    if param == "rate_hz:=10":
        assert "(a double parameter needs a decimal point, e.g. rate_hz:=10.0)" in out.stderr
