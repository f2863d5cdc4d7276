"""``bt-companion sim --ros``: the simulator as a process of its own on the ROS graph; a node drives the robot.

What a robotics user expects of a simulator (Gazebo's ``ros_gz`` bridge, say), and what the
robot's node cannot tell from a real robot:

- ``/clock`` (rosgraph_msgs/Clock) is sim time, every 10 ms of it; the node runs with
  ``use_sim_time:=true`` and ticks on it.
- ``points`` (sensor_msgs/PointCloud2, best effort as LiDAR drivers publish) is each scan of the
  simulated MID-360 at 10 Hz, in the sensor's own frame ``lidar``, stamped with the sim time it
  was taken; ``odom`` (nav_msgs/Odometry, 50 Hz) is the base's odometry (with its drift) in
  ``odom`` with the twist in ``base_link``; ``/tf`` carries odom -> base_link with each
  odometry and ``/tf_static`` (transient local) base_link -> lidar, so RViz draws the cloud
  (where tf2_msgs is installed: every ROS install has it, the PyPI wheels do not; ``--bag``
  records both either way).
- ``cmd_vel`` is obeyed as the base obeys it in every episode: clipped to the base's limits,
  zero after 0.5 s without a command (the base's watchdog), a NaN refused and counted. Its
  type is the one the node publishes, found on the graph: geometry_msgs/Twist, or TwistStamped
  (the node's stamped output, for ros2_control's diff-drive); the bridge takes either.
- At the end the same metrics as ``bt-companion sim`` are printed (the ground truth is here);
  the believed group is the node's, so ``group_id_accuracy`` and its kin are null. Extensions:
  ``end_group_distance_m`` (the robot to the centroid of the current members at the end),
  ``cmd_vel_received``, ``max_command_gap_s`` (the longest sim time between two commands),
  ``real_time_factor`` (as achieved), ``late_s`` (the most wall time the world fell behind its
  ``--rate``: the simulator's own computing, not the node's), ``waited_for_node_s``. The keys of
  what ran in the node (``tick_ms_p50``, ``gate_interventions``, the reasoner's) are null.

**Pacing.** The world runs at a fixed real-time factor, ``--rate`` (sim seconds per wall
second; 1.0 by default, real time), as Gazebo and ``ros2 bag play --rate`` do: the node gets
the wall time a real robot's computer would, and a node too slow for it falls behind as it
would on the robot (its commands come late, its data looks old) -- which is the point of
running the installed node unchanged. On a slow or loaded computer lower ``--rate``: at 0.5
the node has twice the wall time for each tick. Lock-step (advance only when "the" command
for a tick has come) was not chosen: the node sends commands from its tree and from its
collision monitor's own timer, so no message says "the tick is done" without changing the
node. The world is held at t = 0 (``/clock`` 0, the first scan and odometry repeated) until
a node subscribes to ``points`` and publishes ``cmd_vel`` (``--wait-s``) and has sent its
first command (or 5 s more have passed): a node that takes a while to load its tree starts
the episode where the robot stands, not seconds behind its group.

Ctrl-C or SIGTERM ends the episode early; its metrics are still printed (``interrupted``).
"""

from __future__ import annotations

import signal
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from bt_companion.errors import UserError
from bt_companion.model import VelocityCommand
from bt_companion.ros import convert, messages
from bt_companion.ros.typestore import deserialize, rclpy_class
from bt_companion.sim.lidar import LidarConfig
from bt_companion.sim.scenario import load_scenario
from bt_companion.sim.simulation import SimConfig, Simulation

CLOCK_DT_S = 0.01  # /clock, and the physics step, every 10 ms of sim time
ODOM_EVERY = 2  # odometry (and /tf) every 2 clock steps: 50 Hz
HOLD_PUBLISH_S = 0.2  # while holding t = 0, the data is published again this often (wall clock)
FIRST_COMMAND_GRACE_S = 5.0  # after the node is seen, wait this long (wall) for its first command
CMD_TYPES = (messages.TWIST, messages.TWIST_STAMPED)


class _Stop(Exception):
    """SIGTERM: end the episode as Ctrl-C does."""


def _rclpy() -> Any:
    """rclpy with the modules the bridge uses, or a one-line error saying how to get it."""
    try:
        import rclpy
        import rclpy.context
        import rclpy.executors
        import rclpy.signals
    except ImportError:
        raise UserError("--ros needs rclpy: pip install 'bt-companion[ros]', "
                        "or source /opt/ros/jazzy/setup.bash") from None
    return rclpy


class Bridge:
    """The simulation on the ROS graph: publishers, the cmd_vel subscription, and what came in."""

    def __init__(self, sim: Simulation, rclpy: Any, bag: Any | None = None) -> None:
        from nav_msgs.msg import Odometry
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
        from sensor_msgs.msg import PointCloud2

        Clock = rclpy_class("rosgraph_msgs/msg/Clock")  # noqa: N806

        self.sim = sim
        self.rclpy = rclpy
        self.bag = bag
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node("bt_companion_sim", context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._clock = self.node.create_publisher(Clock, "/clock", reliable)
        self._points = self.node.create_publisher(PointCloud2, "points", qos_profile_sensor_data)
        self._odom = self.node.create_publisher(Odometry, "odom", reliable)
        try:  # part of every ROS install, but not of the PyPI wheels (ros-jazzy-common-interfaces)
            TFMessage = rclpy_class(messages.TF_MESSAGE)  # noqa: N806
        except ImportError:
            TFMessage = None  # noqa: N806
        self._tf = None if TFMessage is None else self.node.create_publisher(
            TFMessage, "/tf", QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self._tf_static = None if TFMessage is None else self.node.create_publisher(TFMessage, "/tf_static", latched)
        self.cmd_type: str | None = None
        self.received = 0
        self.refused = 0
        self.last_command_t: float | None = None
        self.max_gap_s = 0.0
        self._scan_t: float | None = None

    # -- out --------------------------------------------------------------------------
    def _publish(self, pub: Any, topic: str, msg: Any, record: bool = True) -> None:
        """``msg`` on the wire (rclpy sends CDR bytes as they are; no publisher: no tf2_msgs) and in the bag."""
        if pub is not None:
            pub.publish(messages.cdr(msg))
        if record and self.bag is not None:
            self.bag.write(topic, self.sim.t, msg)

    def publish_static(self) -> None:
        tf = messages.tf_message(messages.transform(messages.BASE_FRAME, messages.LIDAR_FRAME, self.sim.t,
                                                    self.sim.config.extrinsic))
        self._publish(self._tf_static, "/tf_static", tf)

    def publish_clock(self) -> None:
        self._clock.publish(messages.cdr(messages.clock(self.sim.t)))

    def publish_odometry(self, record: bool = True) -> None:
        """Odometry and odom -> base_link now (``record``: into the bag too; not while holding t = 0)."""
        state = self.sim.robot_state()
        odom = messages.odometry(state)
        tf = messages.tf_message(messages.transform(messages.ODOM_FRAME, messages.BASE_FRAME, state.t, x=state.x,
                                                    y=state.y, yaw=state.yaw))
        self._publish(self._odom, "odom", odom, record)
        self._publish(self._tf, "/tf", tf, record)

    def publish_scan(self, again: bool = False) -> None:
        """The newest scan, once (``again``: while holding t = 0, the same one for a node that joins late)."""
        sim = self.sim
        if sim.points is None or sim.points_t is None or (sim.points_t == self._scan_t and not again):
            return
        self._scan_t = sim.points_t
        msg = messages.pointcloud2(sim.points, sim.points_t, messages.LIDAR_FRAME)
        self._publish(self._points, "points", msg, record=not again)

    # -- in ---------------------------------------------------------------------------
    def node_ready(self) -> bool:
        """A node subscribes to our clouds and publishes cmd_vel; its type decides our subscription."""
        if self.node.count_subscribers("points") == 0:
            return False
        infos = self.node.get_publishers_info_by_topic("/cmd_vel")
        types = [i.topic_type for i in infos if i.topic_type in CMD_TYPES]
        if not types:
            return False
        if self.cmd_type is None:
            from geometry_msgs.msg import Twist, TwistStamped

            self.cmd_type = types[0]
            cls = Twist if self.cmd_type == messages.TWIST else TwistStamped
            self.node.create_subscription(cls, "cmd_vel", self._on_cmd_vel, 10, raw=True)
        return True

    def _on_cmd_vel(self, raw: bytes) -> None:
        sim = self.sim
        assert self.cmd_type is not None
        try:
            cmd = convert.twist_to_command(deserialize(raw, self.cmd_type))
        except convert.MessageError as exc:
            self.refused += 1
            self.node.get_logger().warning(f"cmd_vel refused, the base stops: {exc}", throttle_duration_sec=2.0)
            cmd = VelocityCommand.zero()
        if self.last_command_t is not None:
            self.max_gap_s = max(self.max_gap_s, sim.t - self.last_command_t)
        self.last_command_t = sim.t
        self.received += 1
        sim.robot.command(cmd, sim.t)
        if self.bag is not None:
            self.bag.write("cmd_vel", sim.t, messages.twist(cmd))

    def spin(self, timeout_s: float) -> None:
        self.executor.spin_once(timeout_sec=max(0.0, timeout_s))

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        if self.context.ok():
            self.rclpy.shutdown(context=self.context)


def _end_group_distance(sim: Simulation) -> float | None:
    """The robot's distance (world frame) to the centroid of the current members at the end."""
    members = sim.companions()
    if not members:
        return None
    xy = np.array([sim.people.pos[sim.people.index[m]] for m in members])
    return round(float(np.linalg.norm(xy.mean(axis=0) - np.array([sim.robot.x, sim.robot.y]))), 3)


def run_bridge(scenario: str, seed: int, *, lidar: LidarConfig | None = None, duration_s: float | None = None,
               rate: float = 1.0, wait_s: float = 120.0, record_dir: str | Path | None = None,
               bag: str | Path | None = None) -> dict[str, Any]:
    """Run one episode with the robot driven over ROS (module docstring); the episode's metrics."""
    from bt_companion.sim.runner import check_has_companions

    rclpy = _rclpy()
    sc = load_scenario(scenario)
    check_has_companions(sc)
    writer = None
    if bag is not None:
        from bt_companion.sim.bag_recorder import TOPICS, BagWriter

        writer = BagWriter(bag)
        for topic, (msgtype, offered) in TOPICS.items():
            writer.add(topic, msgtype, offered)
    base = SimConfig()
    sim = Simulation(sc, seed, replace(base, perception="lidar", lidar=lidar or base.lidar))
    recorder = None
    bridge: Bridge | None = None
    old_term = signal.getsignal(signal.SIGTERM)
    finished = False

    def on_term(_signum: int, _frame: Any) -> None:
        raise _Stop

    try:
        if record_dir is not None:
            from bt_companion.sim.recorder import Recorder

            recorder = Recorder(sim, Path(record_dir))
        bridge = live = Bridge(sim, rclpy, writer)
        signal.signal(signal.SIGTERM, on_term)
        sim.listeners.append(lambda _sim: live.publish_scan())
        end_t = sc.duration_s if duration_s is None else duration_s
        interrupted = False
        wall_wait0 = time.monotonic()
        try:
            _hold_until_a_node_drives(bridge, wait_s)
            waited = time.monotonic() - wall_wait0
            bridge.publish_scan()  # the scan at t = 0 goes into the bag too
            bridge.publish_odometry()
            late_s = _run(bridge, end_t, rate)
        except (KeyboardInterrupt, _Stop):
            interrupted, waited, late_s = True, time.monotonic() - wall_wait0, 0.0
        wall = time.monotonic() - wall_wait0 - waited
        result: dict[str, Any] = sim.metrics.result(sim.event_list())
        result.update({
            "real_time_factor": round(sim.t / wall, 3) if wall > 0 and sim.t > 0 else None,
            "seed": seed, "scenario": sc.name, "tree": None, "perception": "lidar",
            "lidar_points": sim.config.lidar.points, "duration_s": round(sim.t, 4),
            "commands": sim.robot.commands, "robot_distance_m": round(sim.distance_m, 3),
            "command_limit_violations": sim.robot.limit_violations,
            # the tree, its reasoners and its gate ran in the node: not known here
            "gate": None, "gate_interventions": None, "reasoner_calls": None, "reasoner_latency_s": None,
            "fallback_s": None, "tick_ms_p50": None, "tick_ms_p95": None, "vlm_steered_frac": None,
            "ros": True, "rate": rate, "cmd_vel_type": bridge.cmd_type, "cmd_vel_received": bridge.received,
            "cmd_vel_refused": bridge.refused, "max_command_gap_s": round(bridge.max_gap_s, 4),
            "end_group_distance_m": _end_group_distance(sim), "waited_for_node_s": round(waited, 3),
            "late_s": round(late_s, 3), "interrupted": interrupted,
        })
        if writer is not None:
            writer.close()
            result["bag"] = str(writer.path)
            result["bag_messages"] = {topic: n for topic, n in writer.counts.items() if n}
        if recorder is not None:
            result["record_dir"] = str(recorder.write(result))
        finished = True
        return result
    finally:
        signal.signal(signal.SIGTERM, old_term)
        if writer is not None and not finished:
            writer.abort()
        if bridge is not None:
            bridge.close()
        sim.close()


def _hold_until_a_node_drives(bridge: Bridge, wait_s: float) -> None:
    """Hold the world at t = 0 until a node is on the graph and has sent its first command (module docstring)."""
    deadline = time.monotonic() + wait_s
    seen_at: float | None = None
    bridge.publish_static()
    next_pub = 0.0
    while True:
        now = time.monotonic()
        if now >= next_pub:
            next_pub = now + HOLD_PUBLISH_S
            bridge.publish_clock()
            bridge.publish_odometry(record=False)
            bridge.publish_scan(again=True)
        if seen_at is None and bridge.node_ready():
            seen_at = now
        if seen_at is not None and (bridge.received > 0 or now - seen_at >= FIRST_COMMAND_GRACE_S):
            return
        if seen_at is None and now >= deadline:
            raise UserError(f"--ros: no node subscribed to 'points' and published 'cmd_vel' within {wait_s:g} s "
                            f"(is `companion --ros-args -p use_sim_time:=true` running with the same "
                            f"ROS_DOMAIN_ID?)")
        bridge.spin(0.02)


def _run(bridge: Bridge, end_t: float, rate: float) -> float:
    """Step the world to ``end_t`` at ``rate`` sim seconds per wall second; the wall time spent behind it."""
    sim = bridge.sim
    k0 = round(sim.t / CLOCK_DT_S)
    wall0 = time.monotonic()
    late = 0.0
    k = 0
    while sim.t < end_t - 1e-9:
        k += 1
        sim.advance_to(min((k0 + k) * CLOCK_DT_S, end_t))  # scans are published as they are taken
        bridge.publish_clock()
        if k % ODOM_EVERY == 0:
            bridge.publish_odometry()
        due = wall0 + k * CLOCK_DT_S / rate
        behind = time.monotonic() - due
        if behind > 0:  # the world itself could not keep the pace: go on at once, count it
            late = max(late, behind)
            bridge.spin(0.0)
        while time.monotonic() < due:  # the node's commands come in while the world waits
            bridge.spin(due - time.monotonic())
    return late


__all__ = ["Bridge", "run_bridge"]
