"""The tree's status as plain data: every node's status and feedback, and the blackboard keys it uses.

Why: "why does the robot do what it does" is answered by which branch ran, which node failed
and what it said, and what the skills saw on the blackboard. py_trees_ros' tree watcher and
Groot show that live; here the same picture is one JSON-able dict, built without ROS, that the
node publishes (``tree_status``, ``bt_companion/ros/visualization.py``), ``bt-companion sim
--watch`` draws in the terminal (``tree/watch.py``) and a test can read.

The snapshot (``format: bt_companion.tree_status/1``)::

    {"format": ..., "t": 12.3, "tree": "Companion", "tick": 123, "status": "RUNNING",
     "root": {"name": "CompanionOrStop", "type": "Selector", "kind": "selector", "memory": false,
              "status": "RUNNING", "feedback": "", "children": [...]},
     "blackboard": {"/group": {"type": "Group", "members": [1, 2, 3], "t": 12.0}, ...}}

The blackboard keys are the ones the tree's ports are wired to (``LoadedTree.keys()``), or,
for a tree built in code, every key its nodes' blackboard clients name. Their values are
summarised, never dumped: tracks as IDs and rounded positions, arrays as their shape,
dataclasses as their fields (one level deep), strings, lists and mappings cut to a few
entries. Summarising never raises: a value that cannot be described becomes a short string
saying so, so an odd value a plugin skill writes cannot break the watcher or the node.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import numpy as np
import py_trees
from py_trees import composites, decorators
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from bt_companion.tree.loader import LITERAL_NAMESPACE, LoadedTree

FORMAT = "bt_companion.tree_status/1"
MAX_TEXT = 160       # characters of a string value or a feedback message
MAX_ITEMS = 12       # entries of a list, tuple, set or mapping
MAX_TRACKS = 24      # tracks listed with their positions
MAX_FIELDS = 12      # fields of a dataclass
MAX_DEPTH = 3        # nesting of summaries
SMALL_ARRAY = 6      # arrays up to this many elements are given by value
DIGITS = 3           # decimals of a float

Reader = Callable[[str], Any]


def _storage_get(key: str) -> Any:
    return py_trees.blackboard.Blackboard.storage.get(key)


# -- the tree ----------------------------------------------------------------------------
def node_kind(node: Behaviour) -> str:
    """What sort of node it is, for the display's symbol: sequence, selector, parallel, decorator, behaviour."""
    if isinstance(node, composites.Sequence):
        return "sequence"
    if isinstance(node, composites.Selector):
        return "selector"
    if isinstance(node, composites.Parallel):
        return "parallel"
    if isinstance(node, decorators.Decorator) or node.children:  # Guard: a node with children of its own
        return "decorator"
    return "behaviour"


def node_snapshot(node: Behaviour) -> dict[str, Any]:
    """One node and its subtree as plain data (name, type, kind, status, feedback, children)."""
    out: dict[str, Any] = {
        "name": str(node.name),
        "type": type(node).__name__,
        "kind": node_kind(node),
        "status": node.status.value if isinstance(node.status, Status) else str(node.status),
        "feedback": _cut(str(node.feedback_message or "")),
    }
    if out["kind"] in ("sequence", "selector"):
        out["memory"] = bool(getattr(node, "memory", False))
    if node.children:
        out["children"] = [node_snapshot(child) for child in node.children]
    return out


def tree_keys(root: Behaviour, tree: LoadedTree | None = None) -> list[str]:
    """The blackboard keys the tree uses, sorted.

    A loaded tree: the keys its ports are wired to (literals and unwired ports left out: the
    latter live under a per-node name nobody reads). A tree built in code: every key its
    nodes' blackboard clients read or write.
    """
    if tree is not None:
        return sorted(tree.keys())
    keys: set[str] = set()
    for node in root.iterate():
        for client in node.blackboards:
            for key in client.read | client.write | client.exclusive:
                keys.add(client.remappings.get(key, key))
    return sorted(k for k in keys if not k.startswith(LITERAL_NAMESPACE))


def tree_snapshot(root: Behaviour, *, keys: Iterable[str] = (), read: Reader | None = None,
                  t: float | None = None, name: str = "", tick: int | None = None) -> dict[str, Any]:
    """The status snapshot of ``root`` (see the module docstring); ``read`` gets a key's value."""
    get = read or _storage_get
    board: dict[str, Any] = {}
    for key in keys:
        try:
            board[key] = summarise(get(key))
        except Exception as exc:  # a reader that fails is reported, not raised
            board[key] = f"<unreadable: {type(exc).__name__}>"
    return {
        "format": FORMAT,
        "t": _num(t) if t is not None else None,
        "tree": name or str(root.name),
        "tick": tick,
        "status": root.status.value if isinstance(root.status, Status) else str(root.status),
        "root": node_snapshot(root),
        "blackboard": board,
    }


def runtime_snapshot(runtime: Any, read: Reader | None = None) -> dict[str, Any]:
    """The snapshot of a running :class:`~bt_companion.tree.runtime.Runtime`, at its clock's time."""
    tree = runtime.tree
    try:
        now: float | None = float(runtime.context.clock.now())
    except Exception:
        now = None
    return tree_snapshot(runtime.root, keys=tree_keys(runtime.root, tree), read=read, t=now,
                         name=tree.name if tree is not None else "", tick=runtime.stats.ticks)


def to_json(snapshot: Mapping[str, Any]) -> str:
    """Compact JSON of a snapshot (strict: no NaN; summaries already replaced them)."""
    return json.dumps(snapshot, separators=(",", ":"), allow_nan=False, ensure_ascii=False)


# -- values ------------------------------------------------------------------------------
def summarise(value: Any, depth: int = MAX_DEPTH) -> Any:
    """A small JSON-able description of any blackboard value; never raises."""
    try:
        return _summarise(value, depth)
    except Exception as exc:
        return f"<{_type_name(value)}: cannot summarise ({type(exc).__name__})>"


def _summarise(value: Any, depth: int) -> Any:
    if value is None or isinstance(value, bool | int):
        return _int_or_bool(value)
    if isinstance(value, float | np.floating):
        return _num(float(value))
    if isinstance(value, np.integer | np.bool_):
        return value.item()
    if isinstance(value, str):
        return _cut(value)
    if isinstance(value, bytes | bytearray | memoryview):
        return f"<{len(value)} bytes>"
    if isinstance(value, Status):
        return value.value
    if isinstance(value, np.ndarray):
        return _array(value)
    if depth <= 0:
        return _cut(f"<{_type_name(value)}>")
    if _is_tracks(value):
        return _tracks(value)
    if type(value).__name__ == "InteractionSpace" and hasattr(value, "unsafe"):
        return _space(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _dataclass(value, depth)
    if isinstance(value, Mapping):
        items = list(value.items())
        out = {_cut(str(k), 40): _summarise(v, depth - 1) for k, v in items[:MAX_ITEMS]}
        if len(items) > MAX_ITEMS:
            out["..."] = f"+{len(items) - MAX_ITEMS} more"
        return out
    if isinstance(value, set | frozenset):
        try:
            members = sorted(value)
        except TypeError:
            members = list(value)
        return _sequence(members, depth)
    if isinstance(value, list | tuple):
        return _sequence(list(value), depth)
    return _cut(f"<{_type_name(value)}: {_safe_repr(value)}>")


def _int_or_bool(value: Any) -> Any:
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 2**53:
        return f"<int of {value.bit_length()} bits>"  # beyond what JSON readers take exactly
    return value


def _num(x: float) -> float | str:
    if not math.isfinite(x):
        return str(x)  # "nan", "inf", "-inf": JSON has no such numbers
    return round(x, DIGITS)


def _cut(text: str, limit: int = MAX_TEXT) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _type_name(value: Any) -> str:
    return type(value).__name__


def _safe_repr(value: Any) -> str:
    try:
        return _cut(repr(value), 80)
    except Exception:
        return "?"


def _sequence(items: list[Any], depth: int) -> list[Any]:
    out = [_summarise(v, depth - 1) for v in items[:MAX_ITEMS]]
    if len(items) > MAX_ITEMS:
        out.append(f"+{len(items) - MAX_ITEMS} more")
    return out


def _array(a: np.ndarray) -> Any:
    if a.size <= SMALL_ARRAY and a.dtype.kind in "biuf":
        return {"array": list(a.shape), "values": [_summarise(v, 0) for v in a.ravel().tolist()]}
    return {"array": list(a.shape), "dtype": str(a.dtype)}


def _is_tracks(value: Any) -> bool:
    return isinstance(value, list | tuple) and len(value) > 0 and all(
        type(v).__name__ == "Track" and hasattr(v, "id") and hasattr(v, "x") for v in value)


def _tracks(tracks: Any) -> dict[str, Any]:
    shown = list(tracks)[:MAX_TRACKS]
    out: dict[str, Any] = {
        "tracks": len(tracks),
        "ids": [_summarise(tr.id, 0) for tr in shown],
        "xy": [[_num(float(tr.x)), _num(float(tr.y))] for tr in shown],
    }
    if len(tracks) > MAX_TRACKS:
        out["..."] = f"+{len(tracks) - MAX_TRACKS} more"
    return out


def _space(space: Any) -> dict[str, Any]:
    unsafe = np.asarray(space.unsafe, dtype=bool)
    blocked = np.asarray(space.blocked, dtype=bool)
    return {
        "type": "InteractionSpace",
        "t": _num(float(space.t)),
        "grid": [int(unsafe.shape[0]), int(unsafe.shape[1])] if unsafe.ndim == 2 else list(unsafe.shape),
        "frame": _cut(str(space.frame), 20),
        "safe": int((~unsafe).sum()),
        "blocked": int(blocked.sum()),
        "members": _summarise(space.members, 1),
    }


def _dataclass(value: Any, depth: int) -> dict[str, Any]:
    fields = dataclasses.fields(value)
    out: dict[str, Any] = {"type": _type_name(value)}
    for f in fields[:MAX_FIELDS]:
        out[f.name] = _summarise(getattr(value, f.name, None), depth - 1)
    if len(fields) > MAX_FIELDS:
        out["..."] = f"+{len(fields) - MAX_FIELDS} fields"
    return out


# -- text --------------------------------------------------------------------------------
_SYMBOLS = {
    ("sequence", False): "[-]", ("sequence", True): "{-}", ("selector", False): "[o]", ("selector", True): "{o}",
    ("parallel", False): "/_/", ("decorator", False): "-^-", ("behaviour", False): "-->",
}
_MARKS_UNICODE = {"SUCCESS": "✓", "FAILURE": "✕", "RUNNING": "*", "INVALID": "-"}
_MARKS_ASCII = {"SUCCESS": "o", "FAILURE": "x", "RUNNING": "*", "INVALID": "-"}


def render_text(snapshot: Mapping[str, Any], *, unicode: bool = True, blackboard: bool = True,
                width: int = 160) -> str:
    """The snapshot as an indented tree with status marks, as py_trees' display draws it.

    ``[o] CompanionOrStop [*]`` / ``--> SensorsFresh [✓] -- fresh: 0.00 s old``; then the
    blackboard keys one a line, each value as compact JSON cut to ``width``. Works on a
    snapshot read back from JSON as well (``ros2 topic echo`` output, a log).
    """
    marks = _MARKS_UNICODE if unicode else _MARKS_ASCII
    t = snapshot.get("t")
    head = [str(snapshot.get("tree") or "tree")]
    if isinstance(t, int | float):
        head.append(f"t={t:.2f} s")
    if snapshot.get("tick") is not None:
        head.append(f"tick {snapshot['tick']}")
    lines = ["  ".join(head) + f": {snapshot.get('status', '?')}"]

    def walk(node: Mapping[str, Any], indent: int) -> None:
        kind = str(node.get("kind", "behaviour"))
        symbol = _SYMBOLS.get((kind, bool(node.get("memory", False))), _SYMBOLS.get((kind, False), "-->"))
        status = str(node.get("status", "INVALID"))
        line = f"{'    ' * indent}{symbol} {node.get('name', '?')} [{marks.get(status, '?')}]"
        feedback = node.get("feedback")
        if feedback:
            line += f" -- {feedback}"
        lines.append(_cut(line, width))
        for child in node.get("children", ()) or ():
            if isinstance(child, Mapping):
                walk(child, indent + 1)

    root = snapshot.get("root")
    if isinstance(root, Mapping):
        walk(root, 0)
    board = snapshot.get("blackboard")
    if blackboard and isinstance(board, Mapping) and board:
        lines.append("blackboard:")
        for key, value in board.items():
            text = json.dumps(value, separators=(",", ":"), ensure_ascii=not unicode, default=str)
            lines.append(_cut(f"  {key}: {text}", width))
    return "\n".join(lines)


__all__ = ["FORMAT", "node_kind", "node_snapshot", "render_text", "runtime_snapshot", "summarise", "to_json",
           "tree_keys", "tree_snapshot"]
