"""``ros2 run bt_companion companion``: the companion tree on a real robot, through rclpy.

The node is the ROS implementation of RobotIO: it keeps the newest LiDAR cloud and
odometry from its subscriptions, publishes body-frame Twist commands, and ticks the
tree on ROS time (so it follows /clock under ``use_sim_time``). Every command passes the
command gate (``control.gate``: the run config's ``safety:`` limits, stale and future-stamped
odometry or clouds, the distance check, the command timeout) before the wire. Diagnostics carry the
tick timing and the fallback in force, so an operator sees when the VLM is not in use.

Two threads. The subscriptions and the gate's collision monitor (a 20 Hz timer: timeout,
stale data, distance check on the newest cloud) run on an executor in a thread of their own;
the tree ticks in the main thread. So a slow tick -- a VLM answer parsed inline, a loaded CPU
-- neither stops the node from taking in data nor leaves the last command standing unchecked.
SIGINT and SIGTERM stop the tree, send zero velocity while the context is still valid, and
exit 0.

Parameters (``--ros-args -p name:=value``):
  tree         tree file or installed tree name             (default: companion)
  config       YAML run config with a ``reasoners:`` mapping (default: none -> offline)
  reasoner     profile that ``vlm`` resolves to               (default: from config)
  rate_hz      tick rate                                      (default: 10.0)
  decisions    decision log (JSONL) path     (default: $ROS_LOG_DIR or ~/.ros/log, bt_companion/decisions.jsonl)
  sensor_x/y/z/yaw   LiDAR mount on the base                  (default: 0, 0, 0.4, 0)
Topics: subscribes ``points`` (sensor_msgs/PointCloud2), ``odom`` (nav_msgs/Odometry);
publishes ``cmd_vel`` (geometry_msgs/Twist), ``/diagnostics``.
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Sequence
from typing import Any

import numpy as np

from bt_companion.io import SensorExtrinsic, SensorFrame
from bt_companion.model import RobotState, VelocityCommand

USAGE = __doc__


def default_decisions_path() -> str:
    """Where a run writes its decision log by default: beside ROS's own logs."""
    import os

    root = os.environ.get("ROS_LOG_DIR") or os.path.join(os.path.expanduser("~"), ".ros", "log")
    return os.path.join(root, "bt_companion", "decisions.jsonl")


class RosRobotIO:
    """RobotIO over rclpy subscriptions and a publisher; callbacks only store the newest data."""

    def __init__(self, node: Any, extrinsic: SensorExtrinsic) -> None:
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import PointCloud2

        from bt_companion.ros import convert

        self._node = node
        self._convert = convert
        self._twist_type = Twist
        self._extrinsic = extrinsic
        self._lock = threading.Lock()
        self._points: np.ndarray | None = None
        self._points_t: float | None = None
        self._robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0)
        self._pub = node.create_publisher(Twist, "cmd_vel", 10)
        node.create_subscription(PointCloud2, "points", self._on_points, qos_profile_sensor_data)
        node.create_subscription(Odometry, "odom", self._on_odom, 20)

    def _on_points(self, msg: Any) -> None:
        try:
            xyz = self._convert.pointcloud2_to_xyz(msg)
        except self._convert.MessageError as exc:
            self._node.get_logger().warning(f"dropped cloud: {exc}", throttle_duration_sec=5.0)
            return
        with self._lock:
            self._points, self._points_t = xyz, self._convert.stamp_to_seconds(msg.header.stamp)

    def _on_odom(self, msg: Any) -> None:
        try:
            state = self._convert.odometry_to_state(msg)
        except self._convert.MessageError as exc:
            self._node.get_logger().warning(f"dropped odometry: {exc}", throttle_duration_sec=5.0)
            return
        with self._lock:
            self._robot = state

    def read(self) -> SensorFrame:
        now = self._node.get_clock().now().nanoseconds * 1e-9
        with self._lock:
            return SensorFrame(t=now, robot=self._robot, points=self._points, points_t=self._points_t,
                               extrinsic=self._extrinsic, mode="ros")

    def command(self, cmd: VelocityCommand) -> None:
        """Publish ``cmd`` (the gate's output); a value the converter refuses goes out as zero."""
        try:
            twist = self._convert.command_to_twist(cmd, self._twist_type)
        except self._convert.MessageError as exc:
            self._node.get_logger().error(f"refused command, sent zero: {exc}", throttle_duration_sec=1.0)
            twist = self._twist_type()
        self._pub.publish(twist)


class RosClock:
    """ROS time (sim time under use_sim_time); the callbacks run in the executor's own thread."""

    POLL_S = 0.005  # how finely waiting checks ROS time (which /clock may drive under use_sim_time)

    def __init__(self, node: Any, stopped: threading.Event) -> None:
        self._node = node
        self._stopped = stopped

    def now(self) -> float:
        return self._node.get_clock().now().nanoseconds * 1e-9

    def sleep_until(self, t: float) -> None:
        while not self._stopped.is_set():
            remaining = t - self.now()
            if remaining <= 0:
                return
            self._stopped.wait(min(remaining, self.POLL_S))
        raise KeyboardInterrupt  # a signal arrived while the tree waited: stop as Ctrl-C does


def _stop_on_signals(stopped: threading.Event) -> None:
    """SIGINT and SIGTERM end the run like Ctrl-C, in the main thread, so the zero command goes out."""
    import signal

    def handler(signum: int, _frame: Any) -> None:
        if stopped.is_set():
            return  # already stopping: a second signal must not cut the zero command short
        stopped.set()
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def _parse_args(argv: Sequence[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="companion", description=USAGE,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration-s", type=float, default=None, help="stop after this long (ROS time)")
    own, _ros = [], []
    args = list(argv)
    if "--ros-args" in args:  # everything after --ros-args belongs to rclpy
        i = args.index("--ros-args")
        own, _ros = args[:i], args[i:]
    else:
        own = args
    return parser.parse_args(own)


def fallback_in_force(reasoner_stats: Any, cell_source: Any) -> str:
    """What an operator must know: which questions run on a fallback now, and why.

    ``reasoner_stats`` is what IdentifyGroup/SelectCell publish (``fallback``: the questions on
    the geometric fallback, ``sources``: the answer in force per question); a ``fixed`` cell
    source means even the geometric cell failed and FixedCell is driving.
    """
    parts: list[str] = []
    if isinstance(reasoner_stats, dict):
        sources = reasoner_stats.get("sources") or {}
        for question in sorted(reasoner_stats.get("fallback") or {}):
            parts.append(f"{question}: {sources.get(question, 'fallback')}")
    if cell_source == "fixed":
        parts.append("cell: fixed cell")
    return "; ".join(parts) if parts else "none"


def _alias_vlm_profile(config: dict[str, Any], reasoner: str, source: str) -> dict[str, Any]:
    """Make the trees' ``reasoner: vlm`` use the profile named by the ``reasoner`` parameter.

    Trees name the role (``vlm``), the operator picks the model at launch: ``-p reasoner:=local``
    points ``vlm`` at the config's ``local`` profile without editing any tree.
    """
    from bt_companion.errors import UserError

    if not reasoner or reasoner == "vlm":
        return config
    profiles = dict(config.get("reasoners") or {})
    if reasoner == "offline" and reasoner not in profiles:
        profiles["offline"] = {"backend": "geometric"}
    if reasoner not in profiles:
        raise UserError(f"reasoner '{reasoner}' is not a profile of {source or 'the run config (none given)'}; "
                        f"profiles: {', '.join(sorted(profiles)) or 'none'}")
    profiles["vlm"] = profiles[reasoner]
    return {**config, "reasoners": profiles}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parse_args(argv)
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.exceptions import ParameterException
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from bt_companion.config import load_run_config
    from bt_companion.control.gate import gate_io
    from bt_companion.decisions import SERVICE_KEY as DECISIONS_KEY
    from bt_companion.decisions import DecisionLog
    from bt_companion.errors import UserError
    from bt_companion.tree import Context, Runtime, load_tree

    # Ctrl-C must stop the robot: with rclpy's own handler the context is gone before the
    # final zero command; without it, SIGINT is a KeyboardInterrupt and the zero goes out.
    rclpy.init(args=[sys.argv[0], *argv], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("companion")
    try:
        params = {
            "tree": node.declare_parameter("tree", "companion").value,
            "config": node.declare_parameter("config", "").value,
            "reasoner": node.declare_parameter("reasoner", "").value,
            "rate_hz": float(node.declare_parameter("rate_hz", 10.0).value),
            "decisions": node.declare_parameter("decisions", "").value,
        }
        extrinsic = SensorExtrinsic(*(float(node.declare_parameter(f"sensor_{k}", d).value)
                                      for k, d in (("x", 0.0), ("y", 0.0), ("z", 0.4), ("yaw", 0.0))))
        config = _alias_vlm_profile(load_run_config(params["config"]), params["reasoner"], params["config"])
        tree = load_tree(params["tree"])
        stopped = threading.Event()
        _stop_on_signals(stopped)
        clock = RosClock(node, stopped)
        # every command passes the gate (limits from the run config's safety:, never the tree)
        io = gate_io(RosRobotIO(node, extrinsic), config, clock)
        decisions = DecisionLog(str(params["decisions"]) or default_decisions_path())
        decisions.record(clock.now(), "episode", ros=True, tree=str(params["tree"]), config=params["config"],
                         rate_hz=params["rate_hz"])
        io.decisions = decisions
        context = Context(io=io, clock=clock, config=config)
        context.services[DECISIONS_KEY] = decisions
        runtime = Runtime(tree=tree, context=context, rate_hz=params["rate_hz"])
        runtime.post_tick.append(io.post_tick)
        # the collision monitor, whatever the tree is doing: timeout, stale data, distance check
        node.create_timer(min(0.05, io.gate.config.command_timeout_s / 4), io.monitor)
        diagnostics = node.create_publisher(DiagnosticArray, "/diagnostics", 1)

        def publish_diagnostics(rt: Runtime) -> None:
            if rt.stats.ticks % max(1, int(params["rate_hz"])):
                return
            status = DiagnosticStatus(name="bt_companion: tree", hardware_id="companion")
            fallback = fallback_in_force(Runtime.blackboard_get("/reasoner_stats"),
                                         Runtime.blackboard_get("/cell_source"))
            status.level = DiagnosticStatus.OK if fallback == "none" else DiagnosticStatus.WARN
            status.message = f"tree {tree.name}: {rt.root.status.value}; fallback: {fallback}"
            s = rt.stats
            status.values = [KeyValue(key="tick_ms_p50", value=f"{s.tick_ms_p50:.2f}"),
                             KeyValue(key="tick_ms_p95", value=f"{s.tick_ms_p95:.2f}"),
                             KeyValue(key="overruns", value=str(s.overruns)),
                             KeyValue(key="fallback", value=str(fallback)),
                             KeyValue(key="gate_interventions", value=str(io.gate.intervention_count))]
            msg = DiagnosticArray(status=[status])
            msg.header.stamp = node.get_clock().now().to_msg()
            diagnostics.publish(msg)

        runtime.post_tick.append(publish_diagnostics)
        node.get_logger().info(f"companion: tree '{tree.name}' from {tree.source} at {params['rate_hz']} Hz")
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spinner = threading.Thread(target=executor.spin, name="companion-sensors", daemon=True)
        spinner.start()
        try:
            runtime.run(duration_s=args.duration_s)
        finally:
            io.stop()  # zero first, while the context is valid; then the sensor thread may go
            executor.shutdown(timeout_sec=1.0)
            spinner.join(timeout=2.0)
            io.stop()  # the monitor may have sent its last brake after the first zero
            decisions.close()
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ParameterException as exc:  # e.g. -p rate_hz:=abc
        print(f"error: ROS parameter: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
