"""The RViz messages of what the tree believes: markers, the grid, circles, the picture and JSON strings.

Why a module of its own: building a message is plain data in, rosbags-typed object out
(``ros/typestore.py``), with no tree, blackboard or publisher behind it, so the same objects
go onto the wire (the node publishes their CDR bytes) and into a rosbag2 (``sim --bag``), and
each is tested on hand-made :class:`~bt_companion.ros.beliefs.Beliefs` without a ROS graph.
What is drawn, and in which namespace and colour, is decided here once; when and whether a
topic is built is ``ros/visualization.py``'s job, and what the values are is ``ros/beliefs.py``'s.

:func:`marker_array` is the ``markers`` topic (DELETEALL, then ``tracks``, ``track_ids``,
``group``, ``space``, ``cell_label``, ``mppi_path`` and ``cbf``: see ``ros/visualization.py``'s
table); :func:`image_message` and :func:`string_message` carry the ``reasoner_image`` and the
JSON topics.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from bt_companion.model import Cell
from bt_companion.reasoning import render
from bt_companion.ros.beliefs import Beliefs
from bt_companion.ros.typestore import msg_type
from bt_companion.space import InteractionSpace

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


# -- pure builders ----------------------------------------------------------------------
def _sec_nsec(t: float) -> tuple[int, int]:
    """Whole seconds and nanoseconds of ``t`` >= 0, the nanoseconds rounded (a carry goes to the seconds)."""
    sec = int(math.floor(t))
    nsec = int(round((t - sec) * 1e9))
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return sec, nsec


def stamp_msg(t: float) -> Any:
    """``builtin_interfaces/Time`` of ``t`` seconds (negative or non-finite: zero)."""
    sec, nsec = _sec_nsec(t if math.isfinite(t) and t > 0 else 0.0)
    return msg_type("builtin_interfaces/msg/Time")(sec=sec, nanosec=nsec)


def header(t: float, frame_id: str) -> Any:
    return msg_type("std_msgs/msg/Header")(stamp=stamp_msg(t), frame_id=frame_id)


def _duration(seconds: float) -> Any:
    sec, nsec = _sec_nsec(max(seconds, 0.0))
    return msg_type("builtin_interfaces/msg/Duration")(sec=sec, nanosec=nsec)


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


__all__ = [
    "BLOCKED", "CBF", "CHOSEN", "CIRCLE_SEGMENTS", "FREE", "GROUP_LINE", "NS_CBF", "NS_CELL_LABEL", "NS_GROUP",
    "NS_PATH", "NS_SPACE", "NS_TRACKS", "NS_TRACK_IDS", "OTHER_PERSON", "PATH", "PERSON_DIAMETER_M",
    "PERSON_HEIGHT_M", "RGBA", "TEXT", "UNSAFE", "cell_colours", "circle_points", "convex_hull", "header",
    "image_message", "marker_array", "new_marker", "space_marker", "stamp_msg", "string_message",
]
