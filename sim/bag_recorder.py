"""``bt-companion sim --bag DIR``: an episode recorded as a ROS 2 bag that ros2 bag, Foxglove and RViz open.

The bag is what a recorder on the robot would have taken (``ros2 bag record``), written by the
pure-Python ``rosbags`` library, so no ROS install is needed:

- rosbag2 version 9 with MCAP storage: Jazzy's own format (since Iron ``ros2 bag record``
  writes MCAP by default, and Jazzy writes metadata version 9). MCAP is one self-describing
  file that Foxglove opens as it is, and ``ros2 bag play DIR`` reads with Jazzy's default
  plugin; sqlite3 would need the bag directory and a plugin Foxglove lacks.
- Every topic carries its Jazzy message definition and type hash (from rosbags' Jazzy
  typestore) and the QoS its publisher would offer (``TOPICS``): best effort for the LiDAR, as
  drivers publish it; transient local for ``/tf_static``, so that ``ros2 bag play`` latches
  it as ``robot_state_publisher`` does; reliable for the rest.
- Receive times are sim time (nanoseconds from the episode's start; no ``/clock`` is
  recorded: ``ros2 bag play --clock`` makes one from them); header stamps are the data's.

Sensor topics (``TOPICS``): ``points`` (sensor_msgs/PointCloud2, every scan, in the sensor's frame
``lidar``), ``odom`` (nav_msgs/Odometry, every frame the tree or the gate read), ``cmd_vel``
(geometry_msgs/Twist, every command that reached the base), ``/tf`` (odom -> base_link with
each odometry) and ``/tf_static`` (base_link -> lidar, the mount, once), so that RViz with the
fixed frame ``odom`` draws the cloud where the robot saw it. Odometry is recorded when it was
read, not at a rate of its own, so that ``bt-companion replay BAG`` reads at every tick the
state the live tree read: the same numbers to the precision the messages carry (stamps in
whole nanoseconds, the yaw through a quaternion: differences of about 1e-16), which leaves
the tree's decisions the same unless one of them sits on a threshold to that precision.

Topics made from the tree's state after a tick are :class:`TickSource` entries of
:func:`tick_sources` (a topic, a type, a period and a function of the runtime; each is one line
there), built by the same functions the node publishes with: ``/diagnostics``
(diagnostic_msgs/DiagnosticArray, once a second) and ``markers`` (visualization_msgs/MarkerArray,
every tick: tracks, the group's hull, the interaction-space grid, the MPPI path, the CBF circles).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from bt_companion.errors import UserError
from bt_companion.io import SensorFrame
from bt_companion.model import RobotState, VelocityCommand
from bt_companion.ros import messages
from bt_companion.ros.bag_io import full_name
from bt_companion.ros.convert import MessageError
from bt_companion.ros.typestore import typestore

if TYPE_CHECKING:
    from bt_companion.sim.simulation import Simulation
    from bt_companion.tree.runtime import Runtime

_INFINITE = QosTime(sec=9223372036, nsec=854775807)  # rmw's "infinite" duration, as ros2 bag record writes it


def qos(reliability: QosReliability, depth: int, durability: QosDurability = QosDurability.VOLATILE) -> Qos:
    """A keep-last QoS profile as a publisher offers it (what rosbag2 stores per topic)."""
    return Qos(history=QosHistory.KEEP_LAST, depth=depth, reliability=reliability, durability=durability,
               deadline=_INFINITE, lifespan=_INFINITE, liveliness=QosLiveliness.AUTOMATIC,
               liveliness_lease_duration=_INFINITE, avoid_ros_namespace_conventions=False)


SENSOR_QOS = qos(QosReliability.BEST_EFFORT, 5)  # rclpy's qos_profile_sensor_data
RELIABLE_QOS = qos(QosReliability.RELIABLE, 10)
TF_QOS = qos(QosReliability.RELIABLE, 100)
TF_STATIC_QOS = qos(QosReliability.RELIABLE, 1, QosDurability.TRANSIENT_LOCAL)

#: The sensor topics: name -> (type, offered QoS).
TOPICS: dict[str, tuple[str, Qos]] = {
    "points": (messages.POINTCLOUD2, SENSOR_QOS),
    "odom": (messages.ODOMETRY, RELIABLE_QOS),
    "cmd_vel": (messages.TWIST, RELIABLE_QOS),
    "/tf": (messages.TF_MESSAGE, TF_QOS),
    "/tf_static": (messages.TF_MESSAGE, TF_STATIC_QOS),
}


def check_new(path: Path) -> None:
    """UserError unless ``path`` can become a new bag directory (rosbag2 never writes into an old one)."""
    if path.exists():
        raise UserError(f"{path}: exists already; a bag is written into a new directory")


class BagWriter:
    """A rosbag2 (version 9, MCAP) being written: topics with their definitions and QoS, then messages.

    ``close()`` writes the metadata; a bag not closed (an episode that raised) is removed
    half-written by ``abort()``, never left to look whole.
    """

    def __init__(self, path: str | Path) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

        self.path = Path(path)
        check_new(self.path)
        try:
            self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
            self._writer.open()
        except (WriterError, OSError) as exc:
            raise UserError(f"{self.path}: cannot write a bag here ({exc})") from None
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}

    def add(self, topic: str, msgtype: str, offered: Qos) -> None:
        """Declare ``topic`` (its Jazzy definition and hash from the typestore)."""
        name = full_name(topic)
        self._connections[name] = self._writer.add_connection(name, msgtype, typestore=typestore(),
                                                              offered_qos_profiles=[offered])
        self.counts[name] = 0

    def write(self, topic: str, t: float, msg: Any) -> None:
        """Write ``msg`` on ``topic`` received at ``t`` seconds (sim time)."""
        name = full_name(topic)
        self._writer.write(self._connections[name], messages.to_ns(t), messages.cdr(msg))
        self.counts[name] += 1

    def custom(self, key: str, value: str) -> None:
        """A key of the metadata's ``custom_data`` (what made the bag: scenario, seed, tree)."""
        self._writer.set_custom_data(key, value)

    def close(self) -> None:
        self._writer.close()

    def abort(self) -> None:
        import shutil

        self._writer.abort()
        shutil.rmtree(self.path, ignore_errors=True)


@dataclass(frozen=True)
class TickSource:
    """A topic made from the tree's state after a tick, at most once every ``period_s`` (sim time).

    ``build(runtime, t)`` returns the message stamped ``t``, or None for nothing this time.
    """

    topic: str
    msgtype: str
    period_s: float
    build: Callable[[Runtime, float], Any]
    offered: Qos = RELIABLE_QOS


def tick_sources(runtime: Runtime) -> list[TickSource]:
    """The tick-made topics of a recorded episode, built by the functions the node publishes with: one line each.

    ``/diagnostics`` once a second, as the node (``bt_companion/ros/diagnostics.py``; it needs
    the command gate, ``runtime.context.io``, so an episode run without one has none), and the
    RViz ``markers`` every tick, as the node publishes them to a subscriber
    (``bt_companion/ros/visualization.py``).
    """
    from bt_companion.ros import diagnostics, visualization

    visuals = visualization.TreeVisuals(runtime)
    markers = visualization.MARKERS
    sources = [TickSource(markers, visualization.TOPIC_TYPES[markers], 0.0,
                          lambda rt, t: next((m for _, _, m in visuals.messages(t, (markers,))), None))]
    if getattr(runtime.context.io, "gate", None) is not None:
        sources.append(TickSource("/diagnostics", diagnostics.TYPE, 1.0,
                                  lambda rt, t: diagnostics.diagnostics_message(t, rt, rt.context.io)))
    return sources


class EpisodeBag:
    """An :class:`~bt_companion.sim.runner.EpisodeObserver` that writes the episode's bag (module docstring)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        check_new(self.path)  # now, before the episode runs; the bag is created when it starts
        self.sources: list[TickSource] = []
        self._due: list[float] = []
        self._writer: BagWriter | None = None
        self._sim: Simulation | None = None
        self._scan_t: float | None = None
        self._odom_at: float | None = None
        self._lidar = messages.LIDAR_FRAME

    @property
    def writer(self) -> BagWriter:
        if self._writer is None:
            raise RuntimeError("EpisodeBag: not attached to an episode")
        return self._writer

    # -- EpisodeObserver ----------------------------------------------------------------
    def attach(self, sim: Simulation, runtime: Runtime) -> None:
        self._writer = BagWriter(self.path)
        self.sources = tick_sources(runtime)
        self._due = [0.0] * len(self.sources)
        for topic, (msgtype, offered) in TOPICS.items():
            self.writer.add(topic, msgtype, offered)
        for source in self.sources:
            self.writer.add(source.topic, source.msgtype, source.offered)
        tree = runtime.tree
        for key, value in (("scenario", sim.nominal.name), ("seed", sim.seed),
                           ("tree", tree.name if tree is not None else "")):
            self.writer.custom(f"bt_companion.{key}", str(value))
        self._sim = sim
        self.writer.write("/tf_static", sim.t, messages.tf_message(
            messages.transform(messages.BASE_FRAME, self._lidar, sim.t, sim.config.extrinsic)))
        sim.listeners.append(self._on_sample)
        self._on_sample(sim)  # the scan at t = 0, taken before anyone listened
        runtime.post_tick.append(self._after_tick)

    def on_read(self, frame: SensorFrame) -> None:
        if self._odom_at is not None and frame.t <= self._odom_at:
            return  # read again at the same instant (the gate's monitor at a scan, then the tick): the same state
        self._odom_at = frame.t
        self._odometry(frame.t, frame.robot)

    def on_command(self, t: float, cmd: VelocityCommand) -> None:
        try:
            self.writer.write("cmd_vel", t, messages.twist(cmd))
        except MessageError:  # what a node would refuse to publish is not on the wire: not in the bag
            return

    def close(self, result: dict[str, Any] | None) -> None:
        if self._writer is None:
            return  # never attached: the episode failed before it started, no bag was begun
        if result is None:
            self.writer.abort()
            return
        self.writer.close()
        result["bag"] = str(self.writer.path)
        result["bag_messages"] = {topic: n for topic, n in self.writer.counts.items() if n}

    # -- sources ------------------------------------------------------------------------
    def _on_sample(self, sim: Simulation) -> None:
        if sim.points is None or sim.points_t is None or sim.points_t == self._scan_t:
            return  # no LiDAR (oracle), or the scan was lost (a fault): nothing new on the wire
        self._scan_t = sim.points_t
        self.writer.write("points", sim.t, messages.pointcloud2(sim.points, sim.points_t, self._lidar))

    def _odometry(self, t: float, state: RobotState) -> None:
        if not all(math.isfinite(v) for v in (state.t, state.x, state.y, state.yaw, state.vx, state.vy, state.wz)):
            return  # a broken odometry (a fault) is what a driver would not publish
        try:
            odom = messages.odometry(state)
            tf = messages.tf_message(messages.transform(messages.ODOM_FRAME, messages.BASE_FRAME, state.t,
                                                        x=state.x, y=state.y, yaw=state.yaw))
        except MessageError:  # a stamp no message can carry (a fault's): not published, not recorded
            return
        self.writer.write("odom", t, odom)
        self.writer.write("/tf", t, tf)

    def _after_tick(self, runtime: Runtime) -> None:
        sim = self._sim
        if sim is None:
            return
        for i, source in enumerate(self.sources):
            if sim.t + 1e-9 < self._due[i]:
                continue
            self._due[i] = sim.t + source.period_s
            msg = source.build(runtime, sim.t)
            if msg is not None:
                self.writer.write(source.topic, sim.t, msg)


__all__ = ["RELIABLE_QOS", "SENSOR_QOS", "TF_QOS", "TF_STATIC_QOS", "TOPICS", "BagWriter", "EpisodeBag",
           "TickSource", "check_new", "qos", "tick_sources"]
