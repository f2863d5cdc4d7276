"""``/diagnostics`` for the companion: a level that says what the robot is doing, and why.

* **OK** -- accompanying: the tree's main branch runs, on the reasoner's own answers.
* **WARN** -- accompanying on a fallback, named: a question answered by the geometric
  fallback (and why the reasoner's answer is not used), the fixed cell, or a fallback
  branch of the tree that keeps the robot moving after the main one failed.
* **ERROR** -- stopped, and why: the failing leaves of the branch the tree fell back from
  (``SensorsFresh: stale: 0.73 s old > 0.50 s``, ``IdentifyGroup: group lost (...)``,
  ``TrackWithMPPICBF: stopped: no admissible command satisfies the CBF``) and the command
  gate's own zeroing rules on the command in force (stale data with its age, no command
  for the timeout, a non-finite command, nothing left to move toward but a person inside the
  stop radius).
* **STALE** -- the tree has not ticked yet.

Before, the node said ``SUCCESS; fallback: none`` at OK while the Stop fallback held the
robot for stale data: the root succeeds *because* Stop does.

The decision is :func:`robot_state_level`, a pure function of plain inputs; :func:`collect`
reads them from a ``Runtime`` and a command gate (duck-typed: anything with the attributes
used, so no py_trees or rclpy here); :func:`diagnostics_message` builds the
``diagnostic_msgs/msg/DiagnosticArray`` as a rosbags message (``ros.typestore``), which the
node publishes as CDR bytes and the simulator's bag recorder writes as it is.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from bt_companion.ros.typestore import msg_type

OK, WARN, ERROR, STALE = 0, 1, 2, 3  # diagnostic_msgs/DiagnosticStatus levels
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}
NAME = "bt_companion: tree"
HARDWARE_ID = "companion"
TYPE = "diagnostic_msgs/msg/DiagnosticArray"

#: Gate rules that, when they left the command at zero, mean the gate stopped the robot.
STOPPING_RULES = ("non_finite", "stale", "timeout", "proximity")


@dataclass(frozen=True)
class RobotState:
    """What an operator is told: the level, a one-word state and a line that names why."""

    level: int
    state: str  # "accompanying", "fallback", "stopped" or "not started"
    message: str


def robot_state_level(*, tree_status: str, failed: Sequence[str] = (), gate_stops: Sequence[str] = (),
                      command_zero: bool = False, fallback: str = "none") -> RobotState:
    """The level and message of what the robot is doing.

    ``tree_status`` is the root's status (``SUCCESS``, ``RUNNING``, ``FAILURE``, ``INVALID``);
    ``failed`` the failing leaves of the branches the tree fell back from (``"Name: why"``,
    :func:`failed_leaves`); ``gate_stops`` why the gate zeroed the command in force;
    ``command_zero`` whether the command in force is zero; ``fallback`` the reasoner fallback
    in force (:func:`fallback_in_force`, ``"none"`` when there is none).

    A failed branch with a zero command is a stop; with a moving command, a fallback branch
    drives. A zero command alone is no stop (a group standing still); the gate's zero is.
    """
    if tree_status == "INVALID":
        return RobotState(STALE, "not started", "not ticked yet")
    if gate_stops or tree_status == "FAILURE" or (failed and command_zero):
        reasons = [*failed, *(f"gate: {g}" for g in gate_stops)]
        what = "tree failed" if tree_status == "FAILURE" else "stopped"
        return RobotState(ERROR, "stopped", f"{what}: {'; '.join(_unique(reasons)) or 'no reason given'}")
    if failed:
        extra = f"; reasoner fallback: {fallback}" if fallback != "none" else ""
        return RobotState(WARN, "fallback", f"on a fallback branch after {'; '.join(_unique(failed))}{extra}")
    if fallback != "none":
        return RobotState(WARN, "fallback", f"accompanying on a fallback: {fallback}")
    return RobotState(OK, "accompanying", "accompanying")


def _unique(items: Iterable[str]) -> list[str]:
    return list(dict.fromkeys(items))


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


def _status(node: Any) -> str:
    status = getattr(node, "status", None)
    return str(getattr(status, "value", status))


def failed_leaves(root: Any) -> list[str]:
    """``"Name: feedback"`` of each leaf whose failure made the tree fall back, in tree order.

    From the root down, only into children that FAILED: a Sequence that failed at its third
    child gives that child's reason; a Selector whose first child failed and second succeeded
    gives the first child's reasons. A fallback inside a branch that still runs (ChooseCell's
    FixedCell after SelectCell) is not descended into: that is the reasoner's fallback, told
    by :func:`fallback_in_force`.
    """
    out: list[str] = []

    def leaf(node: Any) -> None:
        why = str(getattr(node, "feedback_message", "") or "failed")
        out.append(f"{getattr(node, 'name', type(node).__name__)}: {why}")

    def walk(node: Any) -> None:
        for child in getattr(node, "children", None) or ():
            if _status(child) != "FAILURE":
                continue
            if getattr(child, "children", None):
                walk(child)
            else:
                leaf(child)

    if not getattr(root, "children", None):
        if _status(root) == "FAILURE":
            leaf(root)
    else:
        walk(root)
    return out


def gate_stops(gate: Any) -> list[str]:
    """Why the gate left the command in force at zero: its zeroing rules since the last command."""
    gate = getattr(gate, "gate", gate)  # a GatedIO or its CommandGate
    last = getattr(gate, "last_sent", None)
    since = getattr(gate, "last_sent_t", None)
    if last is None or since is None or not last.is_zero():
        return []
    out = []
    for event in reversed(getattr(gate, "events", ())):
        if event.t < since - 1e-9:
            break
        if event.kind in STOPPING_RULES and event.after.is_zero():
            out.append(f"{event.kind}: {event.detail}")
    return _unique(reversed(out))


@dataclass(frozen=True)
class Inputs:
    """The plain inputs of one diagnostics message (what :func:`collect` reads)."""

    tree: str
    tree_status: str
    failed: tuple[str, ...] = ()
    gate_stops: tuple[str, ...] = ()
    command: tuple[float, float, float] = (0.0, 0.0, 0.0)
    fallback: str = "none"
    tip: str = ""
    values: Mapping[str, str] = field(default_factory=dict)

    def state(self) -> RobotState:
        return robot_state_level(tree_status=self.tree_status, failed=self.failed, gate_stops=self.gate_stops,
                                 command_zero=not any(self.command), fallback=self.fallback)


def collect(runtime: Any, gate: Any, extra: Mapping[str, Any] | None = None) -> Inputs:
    """The inputs from a ``tree.Runtime`` (root, stats, blackboard) and a ``GatedIO`` or ``CommandGate``.

    ``extra`` adds key-values the front end knows (the reasoner profile in force, data ages).
    """
    root = runtime.root
    inner = getattr(gate, "gate", gate)
    sent = inner.last_sent
    tip_node = root.tip() if callable(getattr(root, "tip", None)) else None
    stats = runtime.stats
    fallback = fallback_in_force(runtime.blackboard_get("/reasoner_stats"), runtime.blackboard_get("/cell_source"))
    tree = runtime.tree.name if getattr(runtime, "tree", None) is not None else getattr(root, "name", "tree")
    values = {
        "tick_ms_p50": f"{stats.tick_ms_p50:.2f}",
        "tick_ms_p95": f"{stats.tick_ms_p95:.2f}",
        "ticks": str(stats.ticks),
        "overruns": str(stats.overruns),
        "rate_hz": f"{runtime.rate_hz:g}",
        "gate_interventions": str(inner.intervention_count),
        "gate_rules": ", ".join(f"{k}={v}" for k, v in inner.interventions.items() if v) or "none",
        "group_source": str(runtime.blackboard_get("/group_source", "") or ""),
        "cell_source": str(runtime.blackboard_get("/cell_source", "") or ""),
    }
    for key, value in (extra or {}).items():
        values[key] = _text(value)
    return Inputs(tree=str(tree), tree_status=_status(root), failed=tuple(failed_leaves(root)),
                  gate_stops=tuple(gate_stops(inner)), command=(sent.vx, sent.vy, sent.wz), fallback=fallback,
                  tip=getattr(tip_node, "name", "") if tip_node is not None else "", values=values)


def _text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.3f}" if math.isfinite(value) else "none"
    return "none" if value is None else str(value)


def status_message(inputs: Inputs) -> Any:
    """The rosbags ``diagnostic_msgs/msg/DiagnosticStatus`` of ``inputs``."""
    status_t = msg_type("diagnostic_msgs/msg/DiagnosticStatus")
    key_value = msg_type("diagnostic_msgs/msg/KeyValue")
    state = inputs.state()
    values = {
        "state": state.state,
        "tree_status": inputs.tree_status,
        "tip": inputs.tip,
        "fallback": inputs.fallback,
        "stop_reasons": "; ".join([*inputs.failed, *(f"gate: {g}" for g in inputs.gate_stops)]) or "none",
        "command": " ".join(f"{v:.3f}" for v in inputs.command),
        **inputs.values,
    }
    return status_t(level=state.level, name=NAME, message=f"tree {inputs.tree}: {state.message}",
                    hardware_id=HARDWARE_ID, values=[key_value(key=k, value=v) for k, v in values.items()])


def array_message(stamp_s: float, statuses: Sequence[Any]) -> Any:
    """A rosbags ``DiagnosticArray`` of ``statuses`` stamped ``stamp_s`` (seconds, ROS time)."""
    time_t = msg_type("builtin_interfaces/msg/Time")
    header_t = msg_type("std_msgs/msg/Header")
    array_t = msg_type(TYPE)
    sec = math.floor(stamp_s)
    nanosec = min(999_999_999, round((stamp_s - sec) * 1e9))
    return array_t(header=header_t(stamp=time_t(sec=int(sec), nanosec=int(nanosec)), frame_id=""),
                   status=list(statuses))


def diagnostics_message(stamp_s: float, runtime: Any, gate: Any, extra: Mapping[str, Any] | None = None) -> Any:
    """The companion's ``DiagnosticArray`` now: :func:`collect`, then the rosbags message.

    ``runtime`` is a ``tree.Runtime``, ``gate`` the front end's ``GatedIO`` (or its
    ``CommandGate``); ``extra`` key-values the front end adds. Serialize it with
    ``typestore.serialize(msg, diagnostics.TYPE)`` for the wire or write it to a bag.
    """
    return array_message(stamp_s, [status_message(collect(runtime, gate, extra))])


__all__ = ["ERROR", "HARDWARE_ID", "NAME", "OK", "STALE", "STOPPING_RULES", "TYPE", "WARN", "Inputs", "RobotState",
           "array_message", "collect", "diagnostics_message", "failed_leaves", "fallback_in_force", "gate_stops",
           "robot_state_level", "status_message"]
