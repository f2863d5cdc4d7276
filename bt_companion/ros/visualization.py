"""What the tree believes, as ROS messages: RViz markers, the reasoner's picture, the group, the cell, the status.

Why: on a robot the question is always "why is it doing that?". The answer is on the tree's
blackboard (the tracks, the group it believes in, the interaction space with its unsafe and
blocked cells, the chosen cell, MPPI's plan, the CBF's radius) and in the tree's statuses.
This module turns them into messages that RViz and Foxglove show, built with rosbags' types
(``ros/typestore.py``) so the same objects go onto the wire (the node publishes their CDR
bytes) and into a rosbag2 (the simulator's ``--bag``), and are tested without a ROS graph.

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
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from collections import Counter, deque
from collections.abc import Callable, Collection, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from bt_companion.model import Cell, Goal, Group, RobotState, Scene, Track
from bt_companion.reasoning import render
from bt_companion.ros.typestore import msg_type, rclpy_class, serialize
from bt_companion.space import InteractionSpace
from bt_companion.tree.loader import LoadedTree
from bt_companion.tree.runtime import Runtime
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

# Marker namespaces (fixed, so a display can toggle each) and what they draw.
NS_TRACKS, NS_TRACK_IDS, NS_GROUP, NS_SPACE, NS_CELL_LABEL, NS_PATH, NS_CBF = (
    "tracks", "track_ids", "group", "space", "cell_label", "mppi_path", "cbf")
PERSON_HEIGHT_M = 1.7
PERSON_DIAMETER_M = 0.45
CIRCLE_SEGMENTS = 48

RGBA = tuple[float, float, float, float]
FREE: RGBA = (0.55, 0.85, 0.55, 0.35)
UNSAFE: RGBA = (1.0, 0.55, 0.1, 0.55)
BLOCKED: RGBA = (0.55, 0.0, 0.0, 0.75)
CHOSEN: RGBA = (0.1, 0.35, 1.0, 0.95)
OTHER_PERSON: RGBA = (0.6, 0.6, 0.6, 0.8)
GROUP_LINE: RGBA = (0.1, 0.8, 0.2, 1.0)
PATH: RGBA = (0.85, 0.1, 0.85, 1.0)
CBF: RGBA = (1.0, 0.2, 0.2, 0.8)
TEXT: RGBA = (1.0, 1.0, 1.0, 1.0)

Reader = Callable[[str], Any]


# -- where the tree keeps what is drawn -------------------------------------------------
@dataclass(frozen=True)
class VisualKeys:
    """The blackboard keys of the drawn values; the defaults are the shipped companion tree's."""

    tracks: str = "/tracks"
    robot: str = "/robot"
    obstacles: str = "/obstacles"
    group: str = "/group"
    group_source: str = "/group_source"
    space: str = "/space"
    cell: str = "/cell"
    cell_source: str = "/cell_source"
    goal: str = "/goal"
    path: str = "/best_trajectory"
    shield_active: str = "/shield_active"

    @classmethod
    def of_tree(cls, tree: LoadedTree | None) -> VisualKeys:
        """The keys a loaded tree's ports are wired to, found by port name and type; defaults where none is."""
        if tree is None:
            return cls()
        found: dict[str, str] = {}
        by_node: dict[str, dict[str, str]] = {}
        for link in tree.links:
            if link.direction != "out" or link.literal:
                continue
            by_node.setdefault(link.node_path, {})[link.port] = link.key
            kind = _kind_of_port(link.port, link.data_type)
            if kind is not None:
                found.setdefault(kind, link.key)
        for ports in by_node.values():  # a node's 'source' says where its group or cell came from
            if "source" in ports:
                if "group" in ports and ports["group"] == found.get("group"):
                    found.setdefault("group_source", ports["source"])
                if "cell" in ports and ports["cell"] == found.get("cell"):
                    found.setdefault("cell_source", ports["source"])
        return cls(**found)


def _kind_of_port(port: str, data_type: Any) -> str | None:
    by_type = {Group: "group", InteractionSpace: "space", Cell: "cell", Goal: "goal", RobotState: "robot"}
    if isinstance(data_type, type) and data_type in by_type:
        return by_type[data_type]
    return {"tracks": "tracks", "obstacles": "obstacles", "best_trajectory": "path",
            "shield_active": "shield_active"}.get(port)


@dataclass
class Beliefs:
    """What the tree holds now, each value of its expected type or None."""

    t: float
    tracks: tuple[Track, ...] = ()
    robot: RobotState | None = None
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    group: Group | None = None
    group_source: str = ""
    space: InteractionSpace | None = None
    cell: Cell | None = None
    cell_source: str = ""
    goal: Goal | None = None
    path: np.ndarray | None = None  # (T+1, >=2) odom x, y(, yaw)

    @property
    def members(self) -> tuple[Track, ...]:
        """The tracks of the group's members (live ones only)."""
        if self.group is None:
            return ()
        return tuple(tr for tr in self.tracks if tr.id in self.group.members)

    def scene(self) -> Scene | None:
        if self.robot is None:
            return None
        return Scene(t=self.robot.t, robot=self.robot, tracks=self.tracks, obstacles=self.obstacles)


# -- pure builders ----------------------------------------------------------------------
def stamp_msg(t: float) -> Any:
    """``builtin_interfaces/Time`` of ``t`` seconds (negative or non-finite: zero)."""
    t = t if math.isfinite(t) and t > 0 else 0.0
    sec = int(math.floor(t))
    nsec = int(round((t - sec) * 1e9))
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return msg_type("builtin_interfaces/msg/Time")(sec=sec, nanosec=nsec)


def header(t: float, frame_id: str) -> Any:
    return msg_type("std_msgs/msg/Header")(stamp=stamp_msg(t), frame_id=frame_id)


def _duration(seconds: float) -> Any:
    sec = int(math.floor(seconds))
    return msg_type("builtin_interfaces/msg/Duration")(sec=sec, nanosec=int(round((seconds - sec) * 1e9)) % 10**9)


def _point(x: float, y: float, z: float = 0.0) -> Any:
    return msg_type("geometry_msgs/msg/Point")(x=float(x), y=float(y), z=float(z))


def _colour(c: RGBA) -> Any:
    return msg_type("std_msgs/msg/ColorRGBA")(r=float(c[0]), g=float(c[1]), b=float(c[2]), a=float(c[3]))


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, yaw: float = 0.0) -> Any:
    q = msg_type("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
    return msg_type("geometry_msgs/msg/Pose")(position=_point(x, y, z), orientation=q)


def _marker_id(n: int) -> int:
    return int(n) % 2**31  # Marker.id is int32


def new_marker(hdr: Any, ns: str, mid: int, kind: int, *, pose: Any = None, scale: tuple[float, float, float] = (
        1.0, 1.0, 1.0), colour: RGBA = TEXT, lifetime_s: float = 1.0, points: Iterable[Any] = (),
               colours: Iterable[Any] = (), text: str = "", action: int = 0) -> Any:
    """A ``visualization_msgs/Marker`` with every field set (rosbags' types have no defaults)."""
    empty = np.zeros(0, dtype=np.uint8)
    return msg_type("visualization_msgs/msg/Marker")(
        header=hdr, ns=ns, id=_marker_id(mid), type=kind, action=action, pose=pose if pose is not None else _pose(),
        scale=msg_type("geometry_msgs/msg/Vector3")(x=float(scale[0]), y=float(scale[1]), z=float(scale[2])),
        color=_colour(colour), lifetime=_duration(lifetime_s), frame_locked=False, points=list(points),
        colors=list(colours), texture_resource="",
        texture=msg_type("sensor_msgs/msg/CompressedImage")(header=hdr, format="", data=empty),
        uv_coordinates=[], text=text, mesh_resource="",
        mesh_file=msg_type("visualization_msgs/msg/MeshFile")(filename="", data=empty),
        mesh_use_embedded_materials=False)


def convex_hull(points: np.ndarray) -> np.ndarray:
    """The convex hull of (K, 2) points, counter-clockwise from the lowest-leftmost (Andrew's monotone chain).

    Degenerate inputs give what there is: one point, or the two ends of collinear points.
    """
    pts = np.unique(np.asarray(points, dtype=float).reshape(-1, 2), axis=0)  # sorted by x, then y
    if len(pts) <= 2:
        return pts

    def cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    lower: list[np.ndarray] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[np.ndarray] = []
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def circle_points(x: float, y: float, r: float, z: float = 0.05, n: int = CIRCLE_SEGMENTS) -> list[Any]:
    """A closed circle as LINE_STRIP points (n + 1, the first repeated)."""
    a = np.linspace(0.0, 2 * math.pi, n + 1)
    a[-1] = 0.0  # close exactly
    return [_point(x + r * math.cos(t), y + r * math.sin(t), z) for t in a]


def _rgba_of(bgr: tuple[int, int, int], alpha: float = 0.9) -> RGBA:
    return (bgr[2] / 255.0, bgr[1] / 255.0, bgr[0] / 255.0, alpha)


def cell_colours(space: InteractionSpace, chosen: Cell | None) -> np.ndarray:
    """(M, N, 4) RGBA of each cell: chosen > blocked > unsafe > free."""
    rgba = np.empty((*space.unsafe.shape, 4), dtype=float)
    rgba[...] = FREE
    rgba[np.asarray(space.unsafe, dtype=bool)] = UNSAFE
    rgba[np.asarray(space.blocked, dtype=bool)] = BLOCKED
    if chosen is not None and space.contains(chosen.row, chosen.col):
        rgba[chosen.row - 1, chosen.col - 1] = CHOSEN
    return rgba


def marker_array(b: Beliefs, *, frame_id: str = "odom", cbf_radius_m: float | None = None,
                 lifetime_s: float = 1.0, cell_source: str = "") -> Any:
    """The MarkerArray of ``b`` (see the module docstring): DELETEALL first, so nothing stale stays."""
    hdr = header(b.t, frame_id)
    life = lifetime_s
    Marker = msg_type("visualization_msgs/msg/Marker")  # noqa: N806 (a class)
    out = [new_marker(hdr, "", 0, Marker.CUBE, action=Marker.DELETEALL, lifetime_s=0.0)]
    members = {tr.id for tr in b.members}
    palette = render.person_colours(tr.id for tr in b.tracks)  # the reasoner picture's colours
    for tr in b.tracks:
        colour = _rgba_of(palette[int(tr.id)]) if tr.id in members else OTHER_PERSON
        out.append(new_marker(hdr, NS_TRACKS, tr.id, Marker.CYLINDER, pose=_pose(tr.x, tr.y, PERSON_HEIGHT_M / 2),
                              scale=(PERSON_DIAMETER_M, PERSON_DIAMETER_M, PERSON_HEIGHT_M), colour=colour,
                              lifetime_s=life))
        out.append(new_marker(hdr, NS_TRACK_IDS, tr.id, Marker.TEXT_VIEW_FACING,
                              pose=_pose(tr.x, tr.y, PERSON_HEIGHT_M + 0.3), scale=(0.0, 0.0, 0.35), colour=TEXT,
                              lifetime_s=life, text=str(tr.id)))
    if b.members:
        xy = np.array([tr.position for tr in b.members], dtype=float).reshape(-1, 2)
        hull = convex_hull(xy)
        if len(hull) == 1:  # one member: a ring around them stands for the group
            pts = circle_points(float(hull[0, 0]), float(hull[0, 1]), 0.6)
        else:
            pts = [_point(px, py, 0.05) for px, py in np.vstack([hull, hull[:1]])]
        out.append(new_marker(hdr, NS_GROUP, 0, Marker.LINE_STRIP, scale=(0.06, 0.0, 0.0), colour=GROUP_LINE,
                              lifetime_s=life, points=pts))
        cx, cy = xy.mean(axis=0)
        out.append(new_marker(hdr, NS_GROUP, 1, Marker.TEXT_VIEW_FACING,
                              pose=_pose(cx, cy, PERSON_HEIGHT_M + 0.8), scale=(0.0, 0.0, 0.35), colour=GROUP_LINE,
                              lifetime_s=life, text="group " + ", ".join(str(i) for i in sorted(members))))
    if b.space is not None:
        out.append(space_marker(b.space, b.cell, hdr, life))
        if b.cell is not None:
            label = f"cell ({b.cell.row}, {b.cell.col})" + (f" {cell_source}" if cell_source else "")
            out.append(new_marker(hdr, NS_CELL_LABEL, 0, Marker.TEXT_VIEW_FACING, pose=_pose(b.cell.x, b.cell.y, 0.6),
                                  scale=(0.0, 0.0, 0.3), colour=(*CHOSEN[:3], 1.0), lifetime_s=life, text=label))
    if b.path is not None and len(b.path) >= 2:
        out.append(new_marker(hdr, NS_PATH, 0, Marker.LINE_STRIP, scale=(0.05, 0.0, 0.0), colour=PATH, lifetime_s=life,
                              points=[_point(px, py, 0.1) for px, py in np.asarray(b.path, dtype=float)[:, :2]]))
    if cbf_radius_m is not None and cbf_radius_m > 0:
        for tr in b.tracks:
            out.append(new_marker(hdr, NS_CBF, tr.id, Marker.LINE_STRIP, scale=(0.03, 0.0, 0.0), colour=CBF,
                                  lifetime_s=life, points=circle_points(tr.x, tr.y, cbf_radius_m)))
    return msg_type("visualization_msgs/msg/MarkerArray")(markers=out)


def space_marker(space: InteractionSpace, chosen: Cell | None, hdr: Any, lifetime_s: float) -> Any:
    """The grid as one CUBE_LIST in the grid's own frame (the cubes turn with the group's heading)."""
    Marker = msg_type("visualization_msgs/msg/Marker")  # noqa: N806
    local = space.to_local(space.centres).reshape(-1, 2)
    rgba = cell_colours(space, chosen).reshape(-1, 4)
    side = 0.9 * space.params.delta_m
    return new_marker(hdr, NS_SPACE, 0, Marker.CUBE_LIST, pose=_pose(space.origin[0], space.origin[1], 0.0, space.yaw),
                      scale=(side, side, 0.02), colour=(1.0, 1.0, 1.0, 1.0), lifetime_s=lifetime_s,
                      points=[_point(px, py, 0.01) for px, py in local], colours=[_colour(tuple(c)) for c in rgba])


def image_message(bgr: np.ndarray, t: float, frame_id: str = "odom") -> Any:
    """A ``sensor_msgs/Image`` (bgr8) of an OpenCV picture."""
    img = np.ascontiguousarray(bgr, dtype=np.uint8)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) BGR picture, got shape {img.shape}")
    h, w = img.shape[:2]
    return msg_type("sensor_msgs/msg/Image")(header=header(t, frame_id), height=h, width=w, encoding="bgr8",
                                             is_bigendian=0, step=3 * w, data=img.reshape(-1))


def string_message(payload: Mapping[str, Any]) -> Any:
    return msg_type("std_msgs/msg/String")(data=json.dumps(payload, separators=(",", ":"), allow_nan=False))


def source_kind(source: str) -> str:
    """The kind of answer in force, from a skill's ``source``: vlm, geometric, fixed, held, frozen or unknown.

    Sources are ``profile:backend`` for the profile's own answer (``vlm:geometric`` is the
    offline reasoner), ``geometric (fallback: ...)``, ``held (...)``, ``frozen`` and ``fixed``.
    """
    s = (source or "").strip()
    for kind in ("fixed", "geometric", "held", "frozen"):
        if s.startswith(kind):
            return kind
    if ":" in s:
        return "geometric" if s.split(":", 1)[1].strip().startswith("geometric") else "vlm"
    return "unknown"


def _r(x: float | None, nd: int = 3) -> float | None:
    return round(float(x), nd) if x is not None and math.isfinite(float(x)) else None


def group_payload(b: Beliefs) -> dict[str, Any]:
    """The ``group`` topic's JSON: the IDs in force, where they are, where the answer came from, its age."""
    members = b.members
    return {
        "t": _r(b.t),
        "in_force": b.group is not None,
        "ids": sorted(int(i) for i in b.group.members) if b.group is not None else [],
        "visible": sorted(int(tr.id) for tr in members),
        "xy": {str(tr.id): [_r(tr.x, 2), _r(tr.y, 2)] for tr in members},
        "source": source_kind(b.group_source) if b.group is not None else "none",
        "source_detail": b.group_source,
        "age_s": _r(b.t - b.group.t) if b.group is not None else None,
    }


def cell_payload(b: Beliefs, since_s: float | None = None) -> dict[str, Any]:
    """The ``cell`` topic's JSON: the chosen cell (row, col, odom x/y), its source and ages.

    ``age_s``: since the goal was last put on the blackboard; ``held_s``: how long this cell
    from this kind of source has been in force.
    """
    c = b.cell
    return {
        "t": _r(b.t),
        "in_force": c is not None,
        "row": c.row if c is not None else None,
        "col": c.col if c is not None else None,
        "x": _r(c.x) if c is not None else None,
        "y": _r(c.y) if c is not None else None,
        "source": source_kind(b.cell_source) if c is not None else "none",
        "source_detail": b.cell_source,
        "ids": sorted(int(i) for i in b.group.members) if b.group is not None else [],
        "grid": [b.space.n_rows, b.space.n_cols] if b.space is not None else None,
        "safe": bool(b.space.is_safe(c.row, c.col)) if c is not None and b.space is not None else None,
        "age_s": _r(b.t - b.goal.t) if c is not None and b.goal is not None else None,
        "held_s": _r(since_s) if c is not None else None,
    }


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
        self.read: Reader = read or _blackboard_get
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
        self._writers = _writers_of(self.root) if self.root is not None else {}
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
        tracks = tuple(tr for tr in raw_tracks if isinstance(tr, Track) and _finite(tr.x, tr.y)) \
            if isinstance(raw_tracks, tuple | list) else ()  # RViz drops a whole array over one NaN
        robot = _typed(self._current(k.robot, t), RobotState)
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
            group=_typed(self._current(k.group, t), Group), group_source=_text(self.read(k.group_source)),
            space=_typed(self._current(k.space, t), InteractionSpace),
            cell=_typed(self._current(k.cell, t), Cell), cell_source=_text(self.read(k.cell_source)),
            goal=_typed(self._current(k.goal, t), Goal), path=path,
        )

    def _current(self, key: str, t: float) -> Any:
        """The value under ``key`` if the tree holds it now (a writer succeeded or runs), else None."""
        value = self.read(key)
        if value is None:
            return None
        writers = self._writers.get(key)
        if writers:
            return value if any(w.status in (Status.SUCCESS, Status.RUNNING) for w in writers) else None
        stamp = _stamp_of(value)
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


def _blackboard_get(key: str) -> Any:
    return Runtime.blackboard_get(key)


def _typed(value: Any, cls: type) -> Any:
    return value if isinstance(value, cls) else None


def _finite(*xs: Any) -> bool:
    return all(isinstance(x, int | float) and math.isfinite(x) for x in xs)


def _text(value: Any) -> str:
    return value if isinstance(value, str) else ""


def _stamp_of(value: Any) -> float | None:
    if isinstance(value, tuple | list):
        stamps = [s for s in (_stamp_of(v) for v in value[:64]) if s is not None]
        return max(stamps) if stamps else None
    t = getattr(value, "t", None)
    return float(t) if isinstance(t, int | float) and math.isfinite(t) else None


def _writers_of(root: Behaviour) -> dict[str, list[Behaviour]]:
    """Blackboard key -> the nodes that write it (through their ports' blackboard clients)."""
    out: dict[str, list[Behaviour]] = {}
    for node in root.iterate():
        for client in node.blackboards:
            for key in client.write | client.exclusive:
                out.setdefault(client.remappings.get(key, key), []).append(node)
    return out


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
    "CELL", "DEFAULT_PERIODS", "GROUP", "MARKERS", "REASONER_IMAGE", "TOPICS", "TOPIC_TYPES", "TREE_STATUS", "Beliefs",
    "TreeVisuals", "VisualKeys", "attach_visualization", "cell_colours", "cell_payload", "circle_points",
    "convex_hull", "group_payload", "image_message", "marker_array", "new_marker", "source_kind", "space_marker",
    "stamp_msg", "string_message", "warm_up",
]
