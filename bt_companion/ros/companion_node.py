"""``ros2 run bt_companion companion``: the companion tree on a real robot, through rclpy.

The node is the ROS implementation of RobotIO: it keeps the newest LiDAR cloud and
odometry from its subscriptions, publishes body-frame commands on ``cmd_vel``, and ticks the
tree on ROS time (so it follows /clock under ``use_sim_time``). Every command passes the
command gate (``control.gate``: the run config's ``safety:`` limits, stale and future-stamped
odometry or clouds, the distance check, the command timeout) before the wire.

Two threads. The subscriptions, the parameter service and the gate's collision monitor (a
20 Hz timer: timeout, stale data, distance check on the newest cloud) run on an executor in a
thread of their own; the tree ticks in the main thread. So a slow tick -- a VLM answer parsed
inline, a loaded CPU -- neither stops the node from taking in data nor leaves the last command
standing unchecked.

Fail safe: zero velocity goes out, while the ROS context is still valid, on every way out.

* SIGINT and SIGTERM (Ctrl-C, ``ros2 launch`` stopping the node): rclpy's own handlers are off
  (they shut the context down first, so the final zero raised ``RCLError: publisher's context
  is invalid`` and the last command stood). Before the tree runs, a signal interrupts the
  startup; once it runs, a signal only sets ``stopped``: a watcher thread sends zero at once and
  latches the publisher to zero, and the tick loop ends at the next tick boundary. Exit 0, no
  traceback. A second signal while the tree is still ticking interrupts the tick.
* An exception in a tick: zero, the traceback and a one-line error, exit 1.
* A tree or run config that fails to load after the publisher exists (it is made before
  either is read): zero, the one-line error, exit 2.
* The end of ``--duration-s``: zero, exit 0.

The last zero of a node that fails at once waits (bounded) for the base to be discovered and
is repeated until the match has settled (``CommandPublisher.final_zero``); then the node
waits (bounded) for the base to acknowledge it.

Parameters: ``ros/node_params.py`` (every one with a descriptor: description, type, range,
read-only; ``rate_hz`` and ``reasoner`` applied live); the params file is
``config/companion.yaml``. Topics: subscribes ``points`` (sensor_msgs/PointCloud2) and
``odom`` (nav_msgs/Odometry), both best effort (which takes reliable and best-effort
publishers alike); publishes ``cmd_vel`` (geometry_msgs/Twist, or TwistStamped with
``stamped_cmd``) and ``/diagnostics`` (``ros/diagnostics.py``: OK accompanying, WARN on a
fallback, ERROR stopped and why) at 1 Hz.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from typing import Any

from bt_companion.io import SensorExtrinsic, SensorFrame
from bt_companion.model import RobotState, VelocityCommand
from bt_companion.ros.diagnostics import fallback_in_force
from bt_companion.ros.node_params import NODE_NAME
from bt_companion.ros.node_params import alias_vlm_profile as _alias_vlm_profile

USAGE = __doc__
DIAGNOSTICS_PERIOD_S = 1.0  # ROS time between two /diagnostics messages

__all__ = ["CommandPublisher", "RosClock", "RosRobotIO", "StopSignals", "_alias_vlm_profile",
           "default_decisions_path", "fallback_in_force", "main"]


def default_decisions_path() -> str:
    """Where a run writes its decision log by default: beside ROS's own logs."""
    import os

    root = os.environ.get("ROS_LOG_DIR") or os.path.join(os.path.expanduser("~"), ".ros", "log")
    return os.path.join(root, "bt_companion", "decisions.jsonl")


class CommandPublisher:
    """``cmd_vel``, as Twist or TwistStamped; once :meth:`halt` is called, only zero goes out.

    Made before the tree and the run config are read, so that a failure to load them still
    ends with a zero. Thread-safe: the tick thread, the collision monitor and the stop watcher
    all publish through it.
    """

    DISCOVERY_GRACE_S = 3.0  # a publisher this young waits this long for a subscriber before its last zero (wall)
    SETTLE_S = 0.3  # a subscriber matched this recently may not have matched back yet: the zero is repeated
    ACK_TIMEOUT_S = 0.5  # how long the final zero waits for the subscribers' acknowledgement

    def __init__(self, node: Any, *, stamped: bool = False, frame_id: str = "base_link") -> None:
        from geometry_msgs.msg import Twist, TwistStamped

        from bt_companion.ros import convert

        self._node = node
        self._convert = convert
        self._twist_type = Twist
        self._stamped_type = TwistStamped if stamped else None
        self._frame_id = frame_id
        self._lock = threading.Lock()
        self._halted = False
        self._pub = node.create_publisher(TwistStamped if stamped else Twist, "cmd_vel", 10)
        self._created = time.monotonic()
        self.sent = 0

    @property
    def halted(self) -> bool:
        return self._halted

    def publish(self, cmd: VelocityCommand) -> None:
        """Publish ``cmd`` (zero once halted); a value the converter refuses goes out as zero."""
        with self._lock:
            self._send(VelocityCommand.zero() if self._halted else cmd)

    def halt(self) -> None:
        """Send zero now, and only zero from now on."""
        with self._lock:
            self._halted = True
            self._send(VelocityCommand.zero())

    def _send(self, cmd: VelocityCommand) -> None:
        try:
            twist = self._convert.command_to_twist(cmd, self._twist_type)
        except self._convert.MessageError as exc:
            self._node.get_logger().error(f"refused command, sent zero: {exc}", throttle_duration_sec=1.0)
            twist = self._twist_type()
        if self._stamped_type is not None:
            msg = self._stamped_type()
            msg.header.stamp = self._node.get_clock().now().to_msg()
            msg.header.frame_id = self._frame_id
            msg.twist = twist
            twist = msg
        self._pub.publish(twist)
        self.sent += 1

    def final_zero(self) -> None:
        """The last zero: said until a just-matched base surely has it, then waited on until acknowledged.

        A node that ran longer than the grace says it once. A node that fails right after it started may not
        have discovered the base yet, or only just: a volatile reader takes only what is written
        after *it* has matched the writer, a moment after the writer matched it. So a publisher
        younger than ``DISCOVERY_GRACE_S`` repeats the zero every 50 ms until it has been matched
        for ``SETTLE_S`` (or the grace is over: nobody is listening).
        """
        from rclpy.duration import Duration

        self.halt()
        matched_at: float | None = None
        while True:
            now = time.monotonic()
            if matched_at is None and self._pub.get_subscription_count() > 0:
                matched_at = now
            age = now - self._created
            if age >= self.DISCOVERY_GRACE_S or (matched_at is not None and now - matched_at >= self.SETTLE_S):
                break
            time.sleep(0.05)
            self.halt()
        self._pub.wait_for_all_acked(Duration(seconds=self.ACK_TIMEOUT_S))


class RosRobotIO:
    """RobotIO over rclpy subscriptions and a CommandPublisher; callbacks only store the newest data."""

    def __init__(self, node: Any, extrinsic: SensorExtrinsic, commands: CommandPublisher | None = None) -> None:
        from nav_msgs.msg import Odometry
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import PointCloud2

        from bt_companion.ros import convert

        self._node = node
        self._convert = convert
        self._extrinsic = extrinsic
        self._lock = threading.Lock()
        self._points: Any = None
        self._points_t: float | None = None
        self._robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0)
        self._odom_seen = False
        self.commands = commands if commands is not None else CommandPublisher(node)
        # best effort takes reliable and best-effort publishers alike (a reliable subscription
        # would refuse a best-effort odometry driver, and the node would never move)
        node.create_subscription(PointCloud2, "points", self._on_points, qos_profile_sensor_data)
        node.create_subscription(Odometry, "odom", self._on_odom, qos_profile_sensor_data)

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
            self._robot, self._odom_seen = state, True

    def read(self) -> SensorFrame:
        now = self._node.get_clock().now().nanoseconds * 1e-9
        with self._lock:
            return SensorFrame(t=now, robot=self._robot, points=self._points, points_t=self._points_t,
                               extrinsic=self._extrinsic, mode="ros")

    def command(self, cmd: VelocityCommand) -> None:
        """Publish ``cmd`` (the gate's output)."""
        self.commands.publish(cmd)

    def data_ages(self, now: float) -> dict[str, float | None]:
        """How old the newest odometry and scan are (None: none yet), for the diagnostics."""
        with self._lock:
            odom_t = self._robot.t if self._odom_seen else None
            scan_t = self._points_t
        return {"odometry_age_s": None if odom_t is None else now - odom_t,
                "scan_age_s": None if scan_t is None else now - scan_t}


class RosClock:
    """ROS time (sim time under use_sim_time); the callbacks run in the executor's own thread."""

    POLL_S = 0.005  # how finely waiting checks ROS time (which /clock may drive under use_sim_time)

    def __init__(self, node: Any, stopped: threading.Event) -> None:
        self._node = node
        self._stopped = stopped

    def now(self) -> float:
        return self._node.get_clock().now().nanoseconds * 1e-9

    def sleep_until(self, t: float) -> None:
        """Wait for ROS time ``t``; return at once when the node is stopping (the loop then ends)."""
        while not self._stopped.is_set():
            remaining = t - self.now()
            if remaining <= 0:
                return
            self._stopped.wait(min(remaining, self.POLL_S))


class StopSignals:
    """SIGINT and SIGTERM, handled so that the zero command always goes out (see the module docstring).

    While ``running`` is False (startup, and the shutdown after the loop), a first signal raises
    KeyboardInterrupt in the main thread: startup is cut short, shutdown goes on. While the tree
    runs, the first signal only sets ``stopped`` and calls ``on_stop`` from a watcher thread (so
    that nothing is published from inside a signal handler, which may have interrupted a
    publish holding its lock); a second one raises KeyboardInterrupt to end a tick that hangs.
    """

    def __init__(self) -> None:
        self.stopped = threading.Event()
        self.running = False
        self.signal_name = ""

    def install(self) -> None:
        signal.signal(signal.SIGINT, self._handler)
        signal.signal(signal.SIGTERM, self._handler)

    def _handler(self, signum: int, _frame: Any) -> None:
        first = not self.stopped.is_set()
        if first:
            self.signal_name = signal.Signals(signum).name
            self.stopped.set()
        if self.running and not first:
            raise KeyboardInterrupt  # the tree did not stop at the first signal: interrupt the tick
        if not self.running and first:
            raise KeyboardInterrupt  # startup: stop loading

    def watch(self, on_stop: Callable[[], None]) -> threading.Thread:
        """A thread that calls ``on_stop`` as soon as ``stopped`` is set."""
        def run() -> None:
            self.stopped.wait()
            on_stop()

        thread = threading.Thread(target=run, name="companion-stop", daemon=True)
        thread.start()
        return thread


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


def _parameter_error(exc: Exception) -> str:
    """rclpy's message, plus the fix for the usual mistake (an integer for a double)."""
    text = str(exc)
    if "of type 'INTEGER', expecting type 'DOUBLE'" in text:
        text += " (a double parameter needs a decimal point, e.g. rate_hz:=10.0)"
    return text


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parse_args(argv)
    signals = StopSignals()
    signals.install()  # first: a signal from here on stops the node cleanly
    node: Any = None
    commands: CommandPublisher | None = None
    rclpy: Any = None
    code = 0
    try:
        try:
            import rclpy
        except ImportError as exc:
            print(f"error: rclpy is not importable ({exc}): source /opt/ros/jazzy/setup.bash, or pip install "
                  "'bt_companion[ros]'", file=sys.stderr)
            return 2
        from rclpy.exceptions import ParameterException
        from rclpy.signals import SignalHandlerOptions

        from bt_companion.errors import UserError
        from bt_companion.ros import node_params

        try:
            # rclpy's own handlers would shut the context down before the final zero command
            rclpy.init(args=[sys.argv[0], *argv], signal_handler_options=SignalHandlerOptions.NO)
            node = rclpy.create_node(NODE_NAME)
            params = node_params.declare(node)
            for line in node_params.unknown_overrides(getattr(node, "_parameter_overrides", {})):
                node.get_logger().warning(line)
            commands = CommandPublisher(node, stamped=bool(params["stamped_cmd"]),
                                        frame_id=str(params["cmd_frame_id"]))
            _run(node, commands, params, args, signals)
        except UserError as exc:
            _halt(commands)
            print(f"error: {exc}", file=sys.stderr)
            code = 2
        except ParameterException as exc:  # e.g. -p rate_hz:=abc
            _halt(commands)
            print(f"error: ROS parameter: {_parameter_error(exc)}", file=sys.stderr)
            code = 2
        except KeyboardInterrupt:
            _halt(commands)
            code = 0
        except Exception as exc:  # a bug (in a tick, say): stop the robot, then say what happened
            _halt(commands)
            traceback.print_exc()
            print(f"error: {type(exc).__name__}: {exc} (zero velocity sent)", file=sys.stderr)
            code = 1
        finally:
            signals.running = False
            signals.stopped.set()  # from here on a signal cannot cut the final zero short
            _close(node, commands, rclpy)
    except KeyboardInterrupt:  # a signal before rclpy was even imported, or during the closing
        return 0
    return code


def _halt(commands: CommandPublisher | None) -> None:
    if commands is not None:
        commands.halt()


def _close(node: Any, commands: CommandPublisher | None, rclpy: Any) -> None:
    """The final zero while the context is valid, then the node and the context."""
    try:
        if commands is not None:
            commands.final_zero()
    except Exception as exc:  # say it loudly: the base may still be driving
        print(f"error: the final zero command may not have reached the base: {type(exc).__name__}: {exc}",
              file=sys.stderr)
    if node is not None:
        node.destroy_node()
    if rclpy is not None and rclpy.ok():
        rclpy.shutdown()


def _run(node: Any, commands: CommandPublisher, params: dict[str, Any], args: argparse.Namespace,
         signals: StopSignals) -> None:
    """Load the run config and the tree, and tick it until a signal, the duration, or an exception."""
    from rclpy.executors import SingleThreadedExecutor

    from bt_companion.config import load_run_config
    from bt_companion.control.gate import gate_io, safety_config
    from bt_companion.decisions import SERVICE_KEY as DECISIONS_KEY
    from bt_companion.decisions import DecisionLog
    from bt_companion.errors import UserError
    from bt_companion.ros import diagnostics, node_params
    from bt_companion.ros.typestore import serialize
    from bt_companion.tree import Context, Runtime, load_tree

    extrinsic = SensorExtrinsic(*(float(params[f"sensor_{k}"]) for k in ("x", "y", "z", "yaw")))
    robot_io = RosRobotIO(node, extrinsic, commands)
    source = str(params["config"])
    base_config = load_run_config(source)
    timeout_s = safety_config(base_config).command_timeout_s
    why = node_params.check_rate(float(params["rate_hz"]), timeout_s)
    if why:
        raise UserError(f"ROS parameter: {why}")
    tree = load_tree(params["tree"])
    config, _ = node_params.resolve_vlm(base_config, str(params["reasoner"]), source)
    clock = RosClock(node, signals.stopped)
    # every command passes the gate (limits from the run config's safety:, never the tree)
    io = gate_io(robot_io, config, clock)
    decisions = DecisionLog(str(params["decisions"]) or default_decisions_path())
    decisions.record(clock.now(), "episode", ros=True, tree=str(params["tree"]), config=source,
                     rate_hz=params["rate_hz"])
    io.decisions = decisions
    context = Context(io=io, clock=clock, config=config)
    context.services[DECISIONS_KEY] = decisions
    switch = node_params.ReasonerSwitch(context, config, str(params["reasoner"]) or "vlm")
    context.services[switch.KEY] = switch
    runtime = Runtime(tree=tree, context=context, rate_hz=float(params["rate_hz"]))
    runtime.post_tick.append(io.post_tick)
    log = node.get_logger()

    def check_reasoner(name: str) -> str:
        try:
            node_params.resolve_vlm(base_config, name, source)
        except UserError as exc:
            return str(exc)
        return ""

    live = node_params.LiveParameters(command_timeout_s=timeout_s, check_reasoner=check_reasoner)

    def on_set_parameters(parameters: list[Any]) -> Any:
        changes = {p.name: p.value for p in parameters}
        reason = live.check(changes)
        if not reason:
            live.request(changes)
        return node_params.set_result(reason)

    def apply_live(rt: Runtime) -> None:
        """Between two ticks: the rate and the reasoner profile the parameters asked for."""
        changes = live.take()
        if "rate_hz" in changes and float(changes["rate_hz"]) != rt.rate_hz:
            log.info(f"rate_hz: {rt.rate_hz:g} -> {float(changes['rate_hz']):g} Hz")
            rt.set_rate(float(changes["rate_hz"]))
        if "reasoner" in changes:
            name = str(changes["reasoner"]) or "vlm"
            try:
                switch.switch(name, node_params.resolve_vlm(base_config, str(changes["reasoner"]), source)[0])
                context.config = switch.config
                log.info(f"reasoner: the trees' 'vlm' now runs profile '{name}'")
            except Exception as exc:  # building the backend failed: the old profile stays in force
                log.error(f"reasoner '{name}' could not be started, '{switch.profile_name}' stays: "
                          f"{type(exc).__name__}: {exc}")

    node.add_on_set_parameters_callback(on_set_parameters)
    runtime.post_tick.append(apply_live)

    from diagnostic_msgs.msg import DiagnosticArray

    diagnostics_pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
    last_diagnostics = [-math.inf]

    def publish_diagnostics(rt: Runtime) -> None:
        now = clock.now()
        if 0.0 <= now - last_diagnostics[0] < DIAGNOSTICS_PERIOD_S:
            return
        last_diagnostics[0] = now
        extra = {"reasoner": switch.profile_name, **robot_io.data_ages(now)}
        msg = diagnostics.diagnostics_message(now, rt, io, extra)
        diagnostics_pub.publish(serialize(msg, diagnostics.TYPE))

    runtime.post_tick.append(publish_diagnostics)
    from bt_companion.ros.visualization import attach_visualization

    # markers, reasoner_image, group, cell, tree_status: each built and sent only while subscribed
    attach_visualization(node, runtime)
    # the collision monitor, whatever the tree is doing: timeout, stale data, distance check
    node.create_timer(min(0.05, timeout_s / 4), io.monitor)
    log.info(f"companion: tree '{tree.name}' from {tree.source} at {params['rate_hz']} Hz")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, name="companion-sensors", daemon=True)
    watcher = signals.watch(commands.halt)  # a signal: zero at once, whatever the tick is doing
    signals.running = True
    spinner.start()
    try:
        runtime.run(duration_s=args.duration_s, stop=signals.stopped.is_set)
    finally:
        signals.running = False  # from here on a signal cannot cut the shutdown short
        commands.halt()
        executor.shutdown(timeout_sec=1.0)
        spinner.join(timeout=2.0)
        signals.stopped.set()  # releases the watcher (its zero is one more)
        watcher.join(timeout=1.0)
        decisions.close()
        if signals.signal_name:
            log.info(f"companion: {signals.signal_name}: stopped, zero velocity sent")


if __name__ == "__main__":
    sys.exit(main())
