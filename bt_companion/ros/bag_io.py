"""A robot's recorded bag as a RobotIO and a Clock: a tree runs offline on what the robot saw (no rclpy).

``bt-companion replay BAG --tree T`` (``commands/replay.py``) builds the tree as the ROS node
does, behind the same command gate, with ``context.io = gate_io(BagIO(...))`` and
``context.clock = BagClock(...)``:

- **Time is the bag's.** A message becomes visible when its *receive* time (the bag's
  timestamp, when the recorder got it) is reached, as a subscription would have handed it to
  the node; its header stamp stays its data time, which is what freshness is judged on. The
  tree ticks at its rate from the bag's first timestamp (``Runtime``'s loop, unchanged), and
  ``BagClock.sleep_until`` moves time forward, running the gate's collision monitor on the
  node's 20 Hz schedule on the way, as ``SimClock`` steps physics.
- **The data is the node's.** ``read()`` returns the newest odometry and cloud received,
  converted by ``convert.py`` exactly as the node converts them (a message the node would
  drop, this drops too, and counts), with the LiDAR mount from the bag's ``/tf_static``
  (base frame -> the cloud's frame) when it has one, else the node's defaults.
- **Commands go nowhere**: ``command()`` keeps them (sim time, vx, vy, wz), the commands the
  node would have sent.

A bag that cannot be read (not a bag, truncated, a topic missing or of another type) is a
one-line ``UserError`` naming the file and the topic. Time is kept in integer nanoseconds
where messages are compared with it (``messages.to_ns``, the recorder's own rounding), so a
bag written by ``sim --bag`` is replayed tick for tick on the instants it was recorded at, on
the data the live tree read to the messages' precision (stamps in nanoseconds, yaw through a
quaternion: about 1e-16 apart).
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bt_companion.errors import UserError
from bt_companion.io import SensorExtrinsic, SensorFrame
from bt_companion.model import RobotState, VelocityCommand
from bt_companion.ros import convert, messages
from bt_companion.ros.typestore import deserialize

ACCEPTED = {"points": (messages.POINTCLOUD2,), "odom": (messages.ODOMETRY,),
            "cmd_vel": (messages.TWIST, messages.TWIST_STAMPED)}


def full_name(topic: str) -> str:
    """A topic as bags store it: relative names are in the root namespace (``points`` -> ``/points``)."""
    return topic if topic.startswith("/") else "/" + topic


def is_bag(path: Path) -> bool:
    """A rosbag2 directory (with metadata.yaml) or one of its storage files (.mcap, .db3)."""
    return (path.is_dir() and (path / "metadata.yaml").is_file()) or (path.is_file()
                                                                         and path.suffix in (".mcap", ".db3"))


def _reader_errors() -> tuple[type[BaseException], ...]:
    """What rosbags (and the storage under it) raise for a file that is not a whole bag."""
    import sqlite3
    import struct

    from rosbags.rosbag2 import ReaderError

    return (ReaderError, OSError, ValueError, KeyError, IndexError, struct.error, sqlite3.Error, EOFError)


@dataclass
class Bag:
    """An open bag and the connections of the topics the replay reads (``cmd_vel``: empty if not in the bag)."""

    path: Path
    reader: Any
    points: list[Any]
    odom: list[Any]
    cmd_vel: list[Any]
    tf_static: list[Any]
    start_ns: int
    end_ns: int  # the last message's timestamp

    def close(self) -> None:
        self.reader.close()


def open_bag(path: str | Path, points_topic: str = "points", odom_topic: str = "odom",
             cmd_topic: str | None = "cmd_vel") -> Bag:
    """Open ``path`` and find its topics; UserError (one line: the file and the topic) if it will not do."""
    from rosbags.rosbag2 import Reader

    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: no such bag")
    if not is_bag(path):
        inside = sorted(p.name for p in path.glob("*") if p.suffix in (".mcap", ".db3")) if path.is_dir() else []
        hint = f"; to read its storage file alone, name it: {path / inside[0]}" if len(inside) == 1 else ""
        raise UserError(f"{path}: not a rosbag2 (a directory with metadata.yaml, or a .mcap or .db3 file){hint}")
    try:
        reader = Reader(path)
        reader.open()
    except _reader_errors() as exc:
        raise UserError(f"{path}: cannot be read as a rosbag2, truncated or not a bag ({_one_line(exc)})") from None
    try:
        by_topic: dict[str, list[Any]] = {}
        for c in reader.connections:
            by_topic.setdefault(c.topic, []).append(c)
        have = ", ".join(sorted(by_topic)) or "none"

        def find(topic: str, role: str, flag: str) -> list[Any]:
            name = full_name(topic)
            conns = by_topic.get(name, [])
            if not conns:
                raise UserError(f"{path}: no topic '{name}' (topics: {have}); name it with {flag}")
            wrong = sorted({c.msgtype for c in conns} - set(ACCEPTED[role]))
            if wrong:
                raise UserError(f"{path}: topic '{name}' is {', '.join(wrong)}, not {' or '.join(ACCEPTED[role])}")
            if sum(c.msgcount for c in conns) == 0:
                raise UserError(f"{path}: topic '{name}' has no messages")
            return conns

        points = find(points_topic, "points", "--points-topic")
        odom = find(odom_topic, "odom", "--odom-topic")
        cmd: list[Any] = []
        if cmd_topic and by_topic.get(full_name(cmd_topic)):
            cmd = [c for c in by_topic[full_name(cmd_topic)] if c.msgtype in ACCEPTED["cmd_vel"]]
        tf_static = [c for c in by_topic.get("/tf_static", []) if c.msgtype == messages.TF_MESSAGE]
        return Bag(path, reader, points, odom, cmd, tf_static, reader.start_time, reader.end_time - 1)
    except BaseException:
        reader.close()
        raise


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 200 else text[:200] + "..."


def mount_of(bag: Bag, cloud_frame: str, base_frame: str) -> SensorExtrinsic | None:
    """The LiDAR mount from the bag's ``/tf_static`` (``base_frame`` -> ``cloud_frame``), or None.

    A transform that does not decode or is not finite counts as absent.
    """
    unreadable: tuple[type[BaseException], ...] = (convert.MessageError, *_reader_errors())
    try:
        for _, _, raw in bag.reader.messages(connections=bag.tf_static):
            for tf in deserialize(raw, messages.TF_MESSAGE).transforms:
                if tf.child_frame_id.lstrip("/") == cloud_frame.lstrip("/") and \
                        tf.header.frame_id.lstrip("/") == base_frame.lstrip("/"):
                    return messages.extrinsic_of(tf)
    except unreadable:
        return None
    return None


def first_message(bag: Bag, conns: list[Any]) -> Any:
    """The first message on ``conns`` (one topic), decoded (for its frames); UserError if it does not decode."""
    topic = conns[0].topic
    try:
        for conn, _, raw in bag.reader.messages(connections=conns):
            return deserialize(raw, conn.msgtype)
    except _reader_errors() as exc:
        raise UserError(f"{bag.path}: topic '{topic}': {_one_line(exc)}") from None
    except Exception as exc:  # bytes that do not decode as the topic's type
        raise UserError(f"{bag.path}: topic '{topic}': a message does not decode ({type(exc).__name__})") from None
    raise UserError(f"{bag.path}: topic '{topic}' has no messages")


@dataclass
class Dropped:
    """Messages the node would have dropped (logged and skipped): how many per topic, and the first reason."""

    counts: dict[str, int] = field(default_factory=dict)
    first: dict[str, str] = field(default_factory=dict)

    def add(self, topic: str, reason: str) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.first.setdefault(topic, reason)


class BagIO:
    """The RobotIO of a recorded robot (see the module docstring); ``deliver(now_ns)`` is the subscriptions."""

    def __init__(self, bag: Bag, extrinsic: SensorExtrinsic) -> None:
        self.bag = bag
        self.extrinsic = extrinsic
        conns = [*bag.points, *bag.odom, *bag.cmd_vel]
        self._roles = {id(c): role for role, cs in (("points", bag.points), ("odom", bag.odom),
                                                    ("cmd_vel", bag.cmd_vel)) for c in cs}
        self._messages: Iterator[tuple[Any, int, bytes]] = bag.reader.messages(connections=conns)
        self._next: tuple[Any, int, bytes] | None = None
        self._done = False
        self._now = bag.start_ns / 1e9
        self._points: np.ndarray | None = None
        self._points_t: float | None = None
        self._robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0)  # the node's, before any odometry
        self.dropped = Dropped()
        self.received = {"points": 0, "odom": 0, "cmd_vel": 0}
        self.commands: list[tuple[float, VelocityCommand]] = []  # what the node would have sent
        self.recorded_commands: list[tuple[float, VelocityCommand]] = []  # what the bag's cmd_vel says was sent
        self.odometry: list[RobotState] = []  # every odometry received, for the plot

    def deliver(self, now: float) -> None:
        """Take in every message received up to ``now`` (bag time, s), newest last, as the node's callbacks."""
        self._now = now
        now_ns = messages.to_ns(now)
        while True:
            if self._next is None and not self._done:
                try:
                    self._next = next(self._messages)
                except StopIteration:
                    self._done = True
                except _reader_errors() as exc:
                    raise UserError(f"{self.bag.path}: cannot read on at {now:.3f} s ({_one_line(exc)})") from None
            if self._next is None or self._next[1] > now_ns:
                return
            conn, _, raw = self._next
            self._next = None
            self._take(conn, raw)

    def _take(self, conn: Any, raw: bytes) -> None:
        role = self._roles[id(conn)]
        self.received[role] += 1
        try:
            msg = deserialize(raw, conn.msgtype)
            if role == "points":
                xyz = convert.pointcloud2_to_xyz(msg)
                self._points, self._points_t = xyz, convert.stamp_to_seconds(msg.header.stamp)
            elif role == "odom":
                self._robot = convert.odometry_to_state(msg)
                self.odometry.append(self._robot)
            else:
                self.recorded_commands.append((self._now, convert.twist_to_command(msg)))
        except convert.MessageError as exc:
            self.dropped.add(conn.topic, str(exc))
        except Exception as exc:  # bytes that do not decode as their type: the node never sees them either
            self.dropped.add(conn.topic, f"does not decode as {conn.msgtype} ({type(exc).__name__})")

    # -- RobotIO ------------------------------------------------------------------------
    def read(self) -> SensorFrame:
        return SensorFrame(t=self._now, robot=self._robot, points=self._points, points_t=self._points_t,
                           extrinsic=self.extrinsic, mode="ros")

    def command(self, cmd: VelocityCommand) -> None:
        self.commands.append((self._now, cmd))


class BagClock:
    """Bag time: ``sleep_until(t)`` delivers the messages up to t and runs the timers on the way.

    ``every(period_s, fn)`` is a timer on bag time (the ROS node's timers run on ROS time,
    which a replay of its bag is): it fires every ``period_s`` from now, in time order with the others.
    """

    def __init__(self, io: BagIO) -> None:
        self.io = io
        self._t = io.bag.start_ns / 1e9
        self._timers: list[tuple[float, int, float, Callable[[], None]]] = []
        io.deliver(self._t)

    def every(self, period_s: float, fn: Callable[[], None]) -> None:
        heapq.heappush(self._timers, (self._t + period_s, len(self._timers), period_s, fn))

    def now(self) -> float:
        return self._t

    def sleep_until(self, t: float) -> None:
        while self._timers and self._timers[0][0] <= t:
            due, key, period, fn = heapq.heappop(self._timers)
            self._set(due)
            fn()
            heapq.heappush(self._timers, (due + period, key, period, fn))
        self._set(t)

    def _set(self, t: float) -> None:
        if t > self._t:
            self._t = t
            self.io.deliver(t)


__all__ = ["ACCEPTED", "Bag", "BagClock", "BagIO", "Dropped", "first_message", "full_name", "is_bag", "mount_of",
           "open_bag"]
