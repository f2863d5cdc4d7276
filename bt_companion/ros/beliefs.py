"""What the tree believes now, read off its blackboard, and the JSON payloads of it.

Why a module of its own: which blackboard keys hold the drawn values (:class:`VisualKeys`,
found from a loaded tree's port wiring), what a read value must be to count (:class:`Beliefs`,
each value of its expected type or None, and the helpers that judge a raw value), and what the
``group`` and ``cell`` topics say (:func:`group_payload`, :func:`cell_payload`,
:func:`source_kind`) are questions about the tree's beliefs, not about ROS. Kept apart, they
are tested on plain values, and the message builders (``ros/markers.py``) and the publisher
(``ros/visualization.py``) share one reading of them. Nothing here builds a message.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from py_trees.behaviour import Behaviour

from bt_companion.model import Cell, Goal, Group, RobotState, Scene, Track
from bt_companion.space import InteractionSpace
from bt_companion.tree.loader import LoadedTree
from bt_companion.tree.runtime import Runtime

#: A blackboard reader: key -> value (None where the key holds nothing).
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


# -- the JSON payloads ------------------------------------------------------------------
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


# -- judging a value read off the blackboard ---------------------------------------------
def blackboard_get(key: str) -> Any:
    """The live blackboard's value under ``key`` (the default :data:`Reader`)."""
    return Runtime.blackboard_get(key)


def of_type(value: Any, cls: type) -> Any:
    """``value`` if it is a ``cls``, else None: a key holding something else counts as empty."""
    return value if isinstance(value, cls) else None


def all_finite(*xs: Any) -> bool:
    """Whether every one of ``xs`` is a finite number."""
    return all(isinstance(x, int | float) and math.isfinite(x) for x in xs)


def text_of(value: Any) -> str:
    """``value`` if it is a string, else the empty string."""
    return value if isinstance(value, str) else ""


def stamp_of(value: Any) -> float | None:
    """The newest finite ``t`` of a value (or of the first 64 items of a sequence); None without one."""
    if isinstance(value, tuple | list):
        stamps = [s for s in (stamp_of(v) for v in value[:64]) if s is not None]
        return max(stamps) if stamps else None
    t = getattr(value, "t", None)
    return float(t) if isinstance(t, int | float) and math.isfinite(t) else None


def writers_of(root: Behaviour) -> dict[str, list[Behaviour]]:
    """Blackboard key -> the nodes that write it (through their ports' blackboard clients)."""
    out: dict[str, list[Behaviour]] = {}
    for node in root.iterate():
        for client in node.blackboards:
            for key in client.write | client.exclusive:
                out.setdefault(client.remappings.get(key, key), []).append(node)
    return out


__all__ = [
    "Beliefs", "Reader", "VisualKeys", "all_finite", "blackboard_get", "cell_payload", "group_payload", "of_type",
    "source_kind", "stamp_of", "text_of", "writers_of",
]
