"""What the tree believes, as ROS messages: RViz markers, the reasoner's picture, the group, the cell, the status.

Why: on a robot the question is always "why is it doing that?". The answer is on the tree's
blackboard (the tracks, the group it believes in, the interaction space with its unsafe and
blocked cells, the chosen cell, MPPI's plan, the CBF's radius) and in the tree's statuses.
The topics below turn them into messages that RViz and Foxglove show, built with rosbags'
types (``ros/typestore.py``) so the same objects go onto the wire (the node publishes their
CDR bytes) and into a rosbag2 (the simulator's ``--bag``), and are tested without a ROS graph.
This module is the topics' one entry point: which are wanted and due, what the live tree
holds now, and publishing.

Topics (relative names: the node's namespace applies), all in the ``odom`` frame:

==================  ===================================  =====================================================
``markers``         visualization_msgs/msg/MarkerArray   DELETEALL, then: ``tracks`` (cylinders, ID = track ID),
                                                         ``track_ids`` (text), ``group`` (hull, LINE_STRIP, and
                                                         its label), ``space`` (CUBE_LIST: free / unsafe /
                                                         blocked / chosen), ``cell_label``, ``mppi_path``
                                                         (LINE_STRIP), ``cbf`` (a circle at the CBF radius
                                                         around every person, ID = track ID)
``reasoner_image``  sensor_msgs/msg/Image (bgr8)         the interaction-space picture a VLM is shown: the
                                                         reasoner's own last one, else drawn from the tree's
                                                         current beliefs by the same renderer; 1 Hz
``group``           std_msgs/msg/String (JSON)           ``{"ids", "source", "source_detail", "age_s", ...}``
``cell``            std_msgs/msg/String (JSON)           ``{"row", "col", "x", "y", "source", "age_s", ...}``
``tree_status``     std_msgs/msg/String (JSON)           ``tree/snapshot.py``'s snapshot; 1 Hz
==================  ===================================  =====================================================

Only what the tree holds *now* is drawn: a value counts when a node that writes its key
succeeded (or is running) on the last tick, so a grid left on the blackboard after the group
was lost is not shown as if it were current. A tree built in code, or a reader without a
tree, falls back to the values' own stamps.

:class:`TreeVisuals` is the one entry point: ``TreeVisuals(runtime).messages(stamp_s,
wanted)`` returns ``(topic, ROS type name, message)`` for the wanted topics that are due,
building nothing for the others. :func:`attach_visualization` wires it to a live rclpy node,
publishing only topics somebody subscribes to. A bag recorder calls
``messages(stamp, wanted=TOPICS)`` after every tick and writes ``serialize(msg, type)``.

Where the parts live, one job each: ``ros/beliefs.py`` (the keys, :class:`Beliefs` and the
JSON payloads: what the tree believes, with no message in sight), ``ros/markers.py`` (the
messages built from them: the marker array, the picture, the strings) and this module.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections import Counter, deque
from collections.abc import Collection, Mapping
from typing import Any

import cv2
import numpy as np
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from bt_companion.model import Cell, Goal, Group, RobotState, Track
from bt_companion.reasoning import render
from bt_companion.ros.beliefs import (
    Beliefs,
    Reader,
    VisualKeys,
    all_finite,
    blackboard_get,
    cell_payload,
    group_payload,
    of_type,
    source_kind,
    stamp_of,
    text_of,
    writers_of,
)
from bt_companion.ros.markers import image_message, marker_array, string_message
from bt_companion.ros.typestore import msg_type, rclpy_class, serialize
from bt_companion.space import InteractionSpace
from bt_companion.tree.loader import LoadedTree
from bt_companion.tree.snapshot import FORMAT, runtime_snapshot, summarise, to_json

log = logging.getLogger(__name__)

MARKERS, REASONER_IMAGE, GROUP, CELL, TREE_STATUS = "markers", "reasoner_image", "group", "cell", "tree_status"
TOPIC_TYPES: dict[str, str] = {
    MARKERS: "visualization_msgs/msg/MarkerArray",
    REASONER_IMAGE: "sensor_msgs/msg/Image",
    GROUP: "std_msgs/msg/String",
    CELL: "std_msgs/msg/String",
    TREE_STATUS: "std_msgs/msg/String",
}
TOPICS: tuple[str, ...] = tuple(TOPIC_TYPES)
#: Seconds of the run's clock between two messages of a topic (absent: every call). The picture
#: is ~1.4 MB and the status is read by people: once a second is enough for both.
DEFAULT_PERIODS: dict[str, float] = {REASONER_IMAGE: 1.0, TREE_STATUS: 1.0}
FRESH_S = 1.0  # without a tree to ask, a value stamped longer ago than this is not current


# -- the entry point ---------------------------------------------------------------------
class TreeVisuals:
    """Builds the visualisation messages of a running tree, only for the topics wanted and due.

    ``TreeVisuals(runtime)`` reads the live blackboard (``Runtime.blackboard_get``), finds the
    keys from the tree's port wiring (:meth:`VisualKeys.of_tree`), judges what is current by
    the writers' statuses, takes the CBF radius from the controller node (a skill with a
    ``controller.config.person_radius``, i.e. TrackWithMPPICBF, with its CBF on) and the VLM's
    last picture from the run's reasoner services. ``read`` (a key -> value function) replaces
    the blackboard, e.g. with values captured earlier; ``runtime`` may then be None, and
    ``cbf_radius_m`` gives the radius. ``periods`` (topic -> seconds of the clock passed to
    :meth:`messages`) limits how often a topic is built: :data:`DEFAULT_PERIODS`.
    """

    def __init__(self, runtime: Any = None, *, read: Reader | None = None, keys: VisualKeys | None = None,
                 frame_id: str = "odom", cbf_radius_m: float | None = None, lifetime_s: float | None = None,
                 periods: Mapping[str, float] | None = None) -> None:
        if runtime is None and read is None:
            raise ValueError("TreeVisuals needs a runtime or a read function")
        self.runtime = runtime
        self.root: Behaviour | None = getattr(runtime, "root", None)
        self.tree: LoadedTree | None = getattr(runtime, "tree", None)
        self.read: Reader = read or blackboard_get
        self.keys = keys or VisualKeys.of_tree(self.tree)
        self.frame_id = frame_id
        self._cbf_radius = cbf_radius_m
        self._lifetime_s = float(lifetime_s) if lifetime_s is not None else None
        self.periods = dict(DEFAULT_PERIODS if periods is None else periods)
        unknown = sorted(set(self.periods) - set(TOPICS))
        if unknown:
            raise ValueError(f"periods: unknown topics {unknown} (topics: {', '.join(TOPICS)})")
        bad = {k: v for k, v in self.periods.items() if not (isinstance(v, int | float) and 0 <= v < math.inf)}
        if bad:
            raise ValueError(f"periods: seconds must be finite and >= 0, got {bad}")
        self.built: Counter[str] = Counter()  # builder calls per topic
        self.errors: Counter[str] = Counter()  # builders that raised, per topic (or 'beliefs')
        self._last: dict[str, float] = {}
        self._writers = writers_of(self.root) if self.root is not None else {}
        self._trail: deque[tuple[float, float, float]] = deque(maxlen=64)
        self._held: tuple[Any, float] | None = None  # (cell key, since when)
        self._picture_cache: tuple[Any, np.ndarray] | None = None

    @property
    def lifetime_s(self) -> float:
        """How long a marker stays without a newer one: 3 tick periods (the rate may change live), >= 1 s."""
        if self._lifetime_s is not None:
            return self._lifetime_s
        rate = getattr(self.runtime, "rate_hz", None)
        return max(1.0, 3.0 / rate) if isinstance(rate, int | float) and rate > 0 else 1.0

    # -- the one call -------------------------------------------------------------------
    def messages(self, stamp_s: float, wanted: Collection[str] = TOPICS) -> list[tuple[str, str, Any]]:
        """(topic, ROS type name, message) for each wanted topic that is due at ``stamp_s``."""
        unknown = sorted(set(wanted) - set(TOPICS))
        if unknown:
            raise ValueError(f"unknown visualisation topics {unknown} (topics: {', '.join(TOPICS)})")
        due = [topic for topic in TOPICS if topic in wanted and self._due(topic, stamp_s)]
        if not due:
            return []
        try:
            b = self.beliefs(stamp_s)
        except Exception as exc:  # a visual must never stop the robot; say so, and go on
            self._failed("beliefs", exc)
            return []
        since = self._note_cell(b)
        out: list[tuple[str, str, Any]] = []
        for topic in due:
            self.built[topic] += 1
            try:
                msg = self._build(topic, b, since)
            except Exception as exc:
                self._failed(topic, exc)
                continue
            if msg is not None:
                out.append((topic, TOPIC_TYPES[topic], msg))
        return out

    def _failed(self, what: str, exc: Exception) -> None:
        self.errors[what] += 1
        if self.errors[what] == 1 or self.errors[what] % 100 == 0:
            log.warning("visualisation %s not built (%s: %s) [%d so far]", what, type(exc).__name__, exc,
                        self.errors[what])

    def _build(self, topic: str, b: Beliefs, since: float | None) -> Any:
        if topic == MARKERS:
            return marker_array(b, frame_id=self.frame_id, cbf_radius_m=self.cbf_radius_m(),
                                lifetime_s=self.lifetime_s, cell_source=source_kind(b.cell_source))
        if topic == REASONER_IMAGE:
            return self.reasoner_image(b)
        if topic == GROUP:
            return string_message(group_payload(b))
        if topic == CELL:
            return string_message(cell_payload(b, since))
        return msg_type("std_msgs/msg/String")(data=to_json(self.status_snapshot(b.t)))

    def _due(self, topic: str, t: float) -> bool:
        period = self.periods.get(topic, 0.0)
        last = self._last.get(topic)
        if period > 0 and last is not None and last <= t < last + period - 1e-9:
            return False
        self._last[topic] = t
        return True

    # -- what the tree holds --------------------------------------------------------------
    def beliefs(self, t: float) -> Beliefs:
        """The drawn values, typed and current (see the module docstring); also feeds the robot's trail."""
        k = self.keys
        raw_tracks = self._current(k.tracks, t)
        tracks = tuple(tr for tr in raw_tracks if isinstance(tr, Track) and all_finite(tr.x, tr.y)) \
            if isinstance(raw_tracks, tuple | list) else ()  # RViz drops a whole array over one NaN
        robot = of_type(self._current(k.robot, t), RobotState)
        if robot is not None and (not self._trail or robot.t > self._trail[-1][0]):
            self._trail.append((robot.t, robot.x, robot.y))
        obstacles = self.read(k.obstacles)
        try:
            obs = np.asarray(obstacles, dtype=float).reshape(-1, 2) if obstacles is not None else np.zeros((0, 2))
        except (TypeError, ValueError):
            obs = np.zeros((0, 2))
        path = self._current(k.path, t)
        if not (isinstance(path, np.ndarray) and path.dtype.kind in "iuf" and path.ndim == 2 and path.shape[0] >= 2
                and path.shape[1] >= 2 and np.isfinite(path[:, :2]).all()):
            path = None
        return Beliefs(
            t=float(t), tracks=tracks, robot=robot, obstacles=obs,
            group=of_type(self._current(k.group, t), Group), group_source=text_of(self.read(k.group_source)),
            space=of_type(self._current(k.space, t), InteractionSpace),
            cell=of_type(self._current(k.cell, t), Cell), cell_source=text_of(self.read(k.cell_source)),
            goal=of_type(self._current(k.goal, t), Goal), path=path,
        )

    def _current(self, key: str, t: float) -> Any:
        """The value under ``key`` if the tree holds it now (a writer succeeded or runs), else None."""
        value = self.read(key)
        if value is None:
            return None
        writers = self._writers.get(key)
        if writers:
            return value if any(w.status in (Status.SUCCESS, Status.RUNNING) for w in writers) else None
        stamp = stamp_of(value)
        return value if stamp is None or t - stamp <= FRESH_S else None

    def cbf_radius_m(self) -> float | None:
        """The CBF radius of the tree's controller (after the robot's safety floor); None without a CBF."""
        if self._cbf_radius is not None:
            return self._cbf_radius
        for node in self.root.iterate() if self.root is not None else ():
            try:
                config = node.controller.config  # type: ignore[attr-defined]
            except (AttributeError, RuntimeError):  # not a controller, or not set up yet
                continue
            radius = getattr(config, "person_radius", None)
            cbf_on = bool(getattr(config, "shield", False)) or float(getattr(config, "w_cbf", 0.0) or 0.0) > 0
            if isinstance(radius, int | float) and radius > 0 and cbf_on:
                return float(radius)
        return None

    def status_snapshot(self, t: float) -> dict[str, Any]:
        """The tree status snapshot (``tree/snapshot.py``) at ``t``; without a runtime, the drawn keys only."""
        if self.runtime is not None:
            snap = runtime_snapshot(self.runtime, read=self.read)
            snap["t"] = round(float(t), 3)
            return snap
        keys = sorted(set(dataclasses.astuple(self.keys)))
        return {"format": FORMAT, "t": round(float(t), 3), "tree": "", "tick": None, "status": "INVALID",
                "root": None, "blackboard": {key: summarise(self.read(key)) for key in keys}}

    # -- the picture ----------------------------------------------------------------------
    def reasoner_image(self, b: Beliefs) -> Any:
        """The VLM's last interaction-space picture, else the same picture drawn from ``b``; None without a grid."""
        vlm = self.vlm_picture()
        if vlm is not None:
            t, img = vlm
            return image_message(img, t, self.frame_id)
        drawn = self.render_picture(b)
        return image_message(drawn, b.t, self.frame_id) if drawn is not None else None

    def render_picture(self, b: Beliefs) -> np.ndarray | None:
        """What a VLM would be shown now (``reasoning/render.py``), or None when there is no grid to draw."""
        scene = b.scene()
        if scene is None or b.group is None or b.space is None or b.space.n_rows < 2 or b.space.n_cols < 2:
            return None
        trail = np.array(self._trail, dtype=float).reshape(-1, 3)
        return render.render_space_image(scene, b.group, b.space, previous=b.cell, robot_trail=trail)

    def vlm_picture(self) -> tuple[float, np.ndarray] | None:
        """The newest picture a reasoner of this run sent (its ``last_space_png``: (scene t, PNG)), decoded."""
        services = getattr(getattr(self.runtime, "context", None), "services", None)
        if not isinstance(services, Mapping):
            return None
        best: tuple[float, bytes] | None = None
        for service in list(services.values()):
            for reasoner in _reasoner_chain(getattr(service, "reasoner", None)):
                shot = getattr(reasoner, "last_space_png", None)
                if (isinstance(shot, tuple) and len(shot) == 2 and isinstance(shot[1], bytes | bytearray) and shot[1]
                        and (best is None or float(shot[0]) > best[0])):
                    best = (float(shot[0]), bytes(shot[1]))
        if best is None:
            return None
        if self._picture_cache is not None and self._picture_cache[0] == best:
            return best[0], self._picture_cache[1]
        img = cv2.imdecode(np.frombuffer(best[1], dtype=np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            return None
        self._picture_cache = (best, img)
        return best[0], img

    def _note_cell(self, b: Beliefs) -> float | None:
        """How long the current cell (and kind of source) has been in force."""
        if b.cell is None:
            self._held = None
            return None
        key = (b.cell.row, b.cell.col, source_kind(b.cell_source))
        if self._held is None or self._held[0] != key or b.t < self._held[1]:
            self._held = (key, b.t)
        return b.t - self._held[1]


def _reasoner_chain(reasoner: Any, depth: int = 4) -> list[Any]:
    """A reasoner and those it wraps (a fault or replay filter keeps the real one as ``inner``)."""
    chain = []
    while reasoner is not None and depth > 0:
        chain.append(reasoner)
        reasoner = getattr(reasoner, "inner", None)
        depth -= 1
    return chain


def warm_up() -> None:
    """Build the typestore and rosbags' serializers of the topics' types now (~0.2 s, once a process).

    Otherwise the first tick somebody subscribes on pays it, and overruns.
    """
    serialize(marker_array(Beliefs(t=0.0)), TOPIC_TYPES[MARKERS])
    serialize(image_message(np.zeros((1, 1, 3), np.uint8), 0.0), TOPIC_TYPES[REASONER_IMAGE])
    serialize(string_message({}), TOPIC_TYPES[GROUP])


# -- the live node -----------------------------------------------------------------------
def attach_visualization(node: Any, runtime: Any, *, visuals: TreeVisuals | None = None) -> TreeVisuals:
    """Publish the visuals of ``runtime``'s tree from the rclpy ``node``, each topic only while subscribed.

    One publisher per topic (relative names); a post-tick hook asks :class:`TreeVisuals` for
    the topics with a subscriber, stamped with the runtime's clock (ROS time on the node), and
    publishes the CDR bytes. ``markers`` and the JSON topics keep depth 1; ``group``, ``cell``
    and ``tree_status`` are transient-local, so a late ``ros2 topic echo`` sees the last one.
    Returns the TreeVisuals (its ``built`` counts what was built).
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    classes = {topic: rclpy_class(name) for topic, name in TOPIC_TYPES.items()}
    volatile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
    latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    publishers = {topic: node.create_publisher(cls, topic, volatile if topic in (MARKERS, REASONER_IMAGE) else latched)
                  for topic, cls in classes.items()}
    visuals = visuals or TreeVisuals(runtime)
    warm_up()
    failures = Counter[str]()

    def publish_visuals(rt: Any) -> None:
        wanted = [topic for topic, pub in publishers.items() if pub.get_subscription_count() > 0]
        if not wanted:
            return
        for topic, type_name, msg in visuals.messages(float(rt.context.clock.now()), wanted):
            try:
                publishers[topic].publish(serialize(msg, type_name))
            except Exception as exc:  # a closing context, a bad value: never the tick's problem
                failures[topic] += 1
                if failures[topic] == 1 or failures[topic] % 100 == 0:
                    log.warning("visualisation %s not published (%s: %s)", topic, type(exc).__name__, exc)

    runtime.post_tick.append(publish_visuals)
    return visuals


__all__ = [
    "CELL", "DEFAULT_PERIODS", "GROUP", "MARKERS", "REASONER_IMAGE", "TOPICS", "TOPIC_TYPES", "TREE_STATUS",
    "TreeVisuals", "attach_visualization", "warm_up",
]
