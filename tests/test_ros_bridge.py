"""The simulator and the installed node over real DDS: two processes, as on a robot.

``bt-companion sim --ros`` runs scenario s1 for 20 s of sim time, publishing ``/clock``, the
LiDAR and odometry; the installed ``companion`` node, unchanged, drives the robot with
``use_sim_time:=true``. The test process listens like an operator's RViz: ``/cmd_vel`` must
flow, ``/diagnostics`` arrive, and (once ``bt_companion.ros.visualization`` exists) a
``visualization_msgs/MarkerArray`` topic of the node must carry markers when subscribed. At
the end the bridge's metrics, computed from the simulator's ground truth, must say the robot
stayed with its group.

Pacing: the bridge runs at ``--rate 0.5`` (two wall seconds per sim second), so that a loaded
2-core machine still gives the node its tick time; every phase waits, generously, for what it
needs; nothing is timed against the wall clock. A unique ROS_DOMAIN_ID keeps parallel runs apart.
"""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import Twist  # noqa: E402

pytestmark = pytest.mark.slow

BIN = Path(sys.executable).parent
SIM_S = 20.0
RATE = 0.5
# wall clock, per phase: the node and the simulator load torch and pybullet (tens of seconds on a
# loaded machine), then 20 s of sim time take 40 s at RATE; never this long
START_TIMEOUT_S = 180.0
RUN_TIMEOUT_S = 60.0 + 4 * SIM_S / RATE
MARKERS_TYPE = "visualization_msgs/msg/MarkerArray"
HAVE_MARKERS = importlib.util.find_spec("bt_companion.ros.visualization") is not None


def _stop(proc: subprocess.Popen, sig: int = signal.SIGINT) -> None:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def test_the_installed_node_drives_the_simulated_robot_over_dds(tmp_path):
    domain = str(200 + os.getpid() % 30)
    env = {**os.environ, "ROS_DOMAIN_ID": domain, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    # output to files, not pipes: a full pipe would stall a process that logs more than we expect
    bridge_err, node_log = (tmp_path / "bridge.err").open("w"), (tmp_path / "node.log").open("w")
    bridge = subprocess.Popen([str(BIN / "bt-companion"), "sim", "--ros", "--scenario", "s1_baseline",
                               "--duration-s", str(SIM_S), "--rate", str(RATE), "--wait-s", str(START_TIMEOUT_S),
                               "--json"], env=env, stdout=subprocess.PIPE, stderr=bridge_err, text=True)
    node = subprocess.Popen([str(BIN / "companion"), "--ros-args", "-p", "use_sim_time:=true",
                             "-p", f"decisions:={tmp_path / 'decisions.jsonl'}"],
                            env=env, stdout=node_log, stderr=subprocess.STDOUT, text=True)
    os.environ["ROS_DOMAIN_ID"] = domain
    context = rclpy.context.Context()
    rclpy.init(context=context)
    listener = None
    try:
        listener = rclpy.create_node("operator", context=context)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(listener)
        twists: list[Twist] = []
        diags: list[DiagnosticArray] = []
        markers: list = []
        listener.create_subscription(Twist, "cmd_vel", twists.append, 50)
        listener.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 50)
        marker_topic: list[str] = []

        def subscribe_markers() -> None:
            """The node's MarkerArray topic, found on the graph by its type (published only when subscribed)."""
            if marker_topic or not HAVE_MARKERS:
                return
            for name, types in listener.get_topic_names_and_types():
                if MARKERS_TYPE in types and listener.count_publishers(name):
                    from visualization_msgs.msg import MarkerArray

                    listener.create_subscription(MarkerArray, name, markers.append, 10)
                    marker_topic.append(name)
                    return

        deadline = time.monotonic() + START_TIMEOUT_S + RUN_TIMEOUT_S
        while bridge.poll() is None:
            if node.poll() is not None:
                pytest.fail(f"the node exited ({node.returncode}) while the bridge ran:\n"
                            f"{(tmp_path / 'node.log').read_text()}")
            if time.monotonic() > deadline:
                pytest.fail(f"the bridge did not finish 20 s of sim time; {len(twists)} cmd_vel seen")
            subscribe_markers()
            executor.spin_once(timeout_sec=0.05)
        out, _ = bridge.communicate(timeout=60)
        err = (tmp_path / "bridge.err").read_text()
        assert bridge.returncode == 0 and "Traceback" not in err, err
        result = json.loads(out)
        for _ in range(20):  # what was still on its way
            executor.spin_once(timeout_sec=0.02)
    finally:
        if listener is not None:
            listener.destroy_node()
        rclpy.shutdown(context=context)
        os.environ.pop("ROS_DOMAIN_ID", None)
        _stop(bridge)
        _stop(node)
        bridge_err.close()
        node_log.close()
    node_out = (tmp_path / "node.log").read_text()
    assert node.returncode == 0 and "Traceback" not in node_out, node_out

    # the episode ran its 20 s of sim time, driven by the node's commands at its 10 Hz
    assert result["ros"] is True and result["duration_s"] == SIM_S and not result["interrupted"]
    assert result["cmd_vel_type"] == "geometry_msgs/msg/Twist"
    assert result["cmd_vel_received"] >= 0.5 * 10 * SIM_S and result["cmd_vel_refused"] == 0
    assert result["max_command_gap_s"] < 0.5  # never as long as the base's watchdog
    # /cmd_vel flowed on the graph, and it drove the robot forward with its group
    assert len(twists) >= 0.5 * 10 * SIM_S
    assert sum(t.linear.x > 0.5 for t in twists) >= 50
    # the robot stayed with the group: never lagging (> 2.5 m from every member for > 5 s), no
    # collision, a comfortable distance, it walked the group's way, and it ends beside them
    assert result["success"] is True and result["collision"] is False, result
    assert not {"lost_group", "lagged", "collided"} & set(result["failure_labels"]), result
    assert result["comfortable_distance_m"] < 2.5 and result["lag_max_s"] < 5.0
    assert result["robot_distance_m"] > 15.0  # the group walks about 1.1 m/s x 20 s
    assert result["end_group_distance_m"] < 3.5
    # diagnostics, once a second of sim time, from the node's tree
    assert len(diags) >= 5
    assert all(d.status and d.status[0].name.startswith("bt_companion") for d in diags)
    if HAVE_MARKERS:  # the node's RViz markers, published because we subscribed
        assert marker_topic, ("no visualization_msgs/MarkerArray topic on the graph: the node does not publish "
                              "markers (ros.visualization.attach_visualization not called by the node?)")
        assert markers and any(m.markers for m in markers), f"no markers on {marker_topic[0]}"


def test_sim_ros_flags_that_make_no_sense_are_one_line_errors():
    env = {**os.environ, "ROS_DOMAIN_ID": str(200 + (os.getpid() + 7) % 30),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    cases = [
        (["--tree", "companion"], "error: --ros: the tree runs in the ROS node that drives the robot"),
        (["--perception", "oracle"], "error: --ros publishes the LiDAR: --perception oracle has none"),
        (["--rate", "0"], "error: --rate must be in 0.01..100 (sim seconds per wall second), got 0.0"),
        (["--wait-s", "1"], "error: --ros: no node subscribed to 'points' and published 'cmd_vel' within 1 s"),
    ]
    for flags, expected in cases:
        out = subprocess.run([str(BIN / "bt-companion"), "sim", "--ros", "--scenario", "s1_baseline", *flags],
                             env=env, capture_output=True, text=True, timeout=120)
        assert out.returncode == 2, out.stderr
        last = out.stderr.strip().splitlines()[-1]
        assert last.startswith(expected) and "Traceback" not in out.stderr, out.stderr


def test_the_bridge_takes_the_command_type_the_node_publishes_and_refuses_nan():
    """A node publishing geometry_msgs/TwistStamped (the node's stamped_cmd) is found on the graph and obeyed."""
    import dataclasses

    from geometry_msgs.msg import TwistStamped
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import PointCloud2

    from bt_companion.sim.lidar import LidarConfig
    from bt_companion.sim.ros_bridge import Bridge
    from bt_companion.sim.scenario import load_scenario
    from bt_companion.sim.simulation import SimConfig, Simulation

    domain = str(200 + (os.getpid() + 13) % 30)
    os.environ["ROS_DOMAIN_ID"] = domain
    sim = Simulation(load_scenario("s1_baseline"), 0, dataclasses.replace(
        SimConfig(), perception="lidar", lidar=LidarConfig(points=500, threads=1)))
    bridge = Bridge(sim, rclpy)
    context = rclpy.context.Context()
    rclpy.init(context=context)
    fake = rclpy.create_node("stamped_driver", context=context)
    try:
        fake.create_subscription(PointCloud2, "points", lambda _m: None, qos_profile_sensor_data)
        pub = fake.create_publisher(TwistStamped, "cmd_vel", 10)

        def until(cond, what: str) -> None:
            deadline = time.monotonic() + 60.0
            while not cond():
                assert time.monotonic() < deadline, what
                bridge.spin(0.02)

        until(bridge.node_ready, "the bridge did not see the stamped publisher and the points subscriber")
        assert bridge.cmd_type == "geometry_msgs/msg/TwistStamped"
        cmd = TwistStamped()
        cmd.header.frame_id = "base_link"
        cmd.twist.linear.x, cmd.twist.angular.z = 0.7, -0.2
        until(lambda: pub.get_subscription_count() > 0, "the bridge's cmd_vel subscription did not match")
        pub.publish(cmd)
        until(lambda: bridge.received >= 1, "no command taken")
        assert (sim.robot.cmd.vx, sim.robot.cmd.vy, sim.robot.cmd.wz) == (0.7, 0.0, -0.2)
        cmd.twist.linear.x = float("nan")
        pub.publish(cmd)
        until(lambda: bridge.received >= 2, "no second command taken")
        assert bridge.refused == 1 and sim.robot.cmd.is_zero()  # a NaN stops the base, never drives it
    finally:
        fake.destroy_node()
        rclpy.shutdown(context=context)
        bridge.close()
        sim.close()
        os.environ.pop("ROS_DOMAIN_ID", None)
