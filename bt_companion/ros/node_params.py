"""The companion node's ROS parameters, declared once, and the two it applies while it runs.

Why one table: the node declares every parameter from :data:`PARAMS` with a
``ParameterDescriptor`` (description, type, range, read-only), ``config/companion.yaml``
lists the same names with the same defaults (a test keeps them equal), and the README's
table is this one. A parameter is read-only unless the node applies a change at run time:
``rate_hz`` (the tick rate, from the next tick on) and ``reasoner`` (the profile behind the
trees' ``vlm`` role, swapped between two ticks). rclpy itself refuses a read-only parameter,
a value of the wrong type and one out of range; :class:`LiveParameters` refuses what only this
node knows is wrong (a rate slower than the command gate's timeout, a profile the run config
does not have), with the reason in the ``SetParametersResult``.

rclpy is imported only inside :func:`descriptor` and :func:`declare`, so the table, the checks
and :class:`ReasonerSwitch` are tested without a ROS graph.
"""

from __future__ import annotations

import difflib
import math
import threading
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from bt_companion.errors import UserError

#: The node's name, and so the key of its section in a params file.
NODE_NAME = "companion"


@dataclass(frozen=True)
class NodeParam:
    """One ROS parameter: its default fixes its type (str, float, bool); ``minimum``/``maximum`` its range."""

    name: str
    default: str | float | bool
    description: str
    minimum: float | None = None
    maximum: float | None = None
    read_only: bool = True

    @property
    def type_name(self) -> str:
        return {bool: "bool", float: "double", str: "string"}[type(self.default)]

    def range_text(self) -> str:
        """The range as the README shows it (empty: none)."""
        if self.minimum is None and self.maximum is None:
            return ""
        return f"{self.minimum:g} .. {self.maximum:g}"


PARAMS: tuple[NodeParam, ...] = (
    NodeParam("tree", "companion", "tree file, or the name of an installed tree (trees/NAME.yaml)"),
    NodeParam("config", "", "run config YAML (reasoners:, safety:, control:, plugins:); empty: none, so the "
                            "offline geometric reasoner and the default safety limits"),
    NodeParam("reasoner", "", "run-config profile the trees' 'vlm' role uses (or 'offline'); empty: the "
                              "config's own 'vlm' profile. Applied live, between two ticks", read_only=False),
    NodeParam("rate_hz", 10.0, "tick rate of the tree (Hz); its period must be shorter than the safety "
                               "command_timeout_s. Applied live, from the next tick on",
              minimum=1.0, maximum=100.0, read_only=False),
    NodeParam("decisions", "", "decision log (JSONL) path; empty: $ROS_LOG_DIR or ~/.ros/log, "
                               "bt_companion/decisions.jsonl"),
    NodeParam("sensor_x", 0.0, "LiDAR mount on the base: x forward (m)", minimum=-5.0, maximum=5.0),
    NodeParam("sensor_y", 0.0, "LiDAR mount on the base: y left (m)", minimum=-5.0, maximum=5.0),
    NodeParam("sensor_z", 0.4, "LiDAR mount on the base: height above the ground (m)", minimum=0.0, maximum=5.0),
    NodeParam("sensor_yaw", 0.0, "LiDAR mount on the base: yaw (rad)", minimum=-math.pi, maximum=math.pi),
    NodeParam("stamped_cmd", False, "publish geometry_msgs/TwistStamped on cmd_vel (what Jazzy's ros2_control "
                                    "diff_drive_controller takes) instead of geometry_msgs/Twist"),
    NodeParam("cmd_frame_id", "base_link", "header.frame_id of a stamped command"),
)

BY_NAME: dict[str, NodeParam] = {p.name: p for p in PARAMS}

#: Parameters rclpy declares on every node; a params file may set them.
ROS_OWN = ("use_sim_time", "start_type_description_service")


def _rcl_msgs() -> Any:
    """``rcl_interfaces.msg`` (imported by name: the module has no type information for mypy)."""
    import importlib

    return importlib.import_module("rcl_interfaces.msg")


def descriptor(param: NodeParam) -> Any:
    """The rcl_interfaces ParameterDescriptor of ``param``."""
    msgs = _rcl_msgs()
    kinds = msgs.ParameterType
    kind = {bool: kinds.PARAMETER_BOOL, float: kinds.PARAMETER_DOUBLE, str: kinds.PARAMETER_STRING}[type(param.default)]
    d = msgs.ParameterDescriptor(name=param.name, type=kind, description=param.description, read_only=param.read_only)
    if param.minimum is not None and param.maximum is not None:
        d.floating_point_range = [msgs.FloatingPointRange(from_value=float(param.minimum),
                                                          to_value=float(param.maximum), step=0.0)]
    return d


def set_result(reason: str) -> Any:
    """The ``SetParametersResult`` of a parameter callback: refused with ``reason``, accepted when it is empty."""
    return _rcl_msgs().SetParametersResult(successful=not reason, reason=reason)


def declare(node: Any) -> dict[str, Any]:
    """Declare every parameter of :data:`PARAMS` on ``node``; their values (overrides applied) by name.

    rclpy raises ``ParameterException`` for an override of the wrong type or out of range.
    """
    return {p.name: node.declare_parameter(p.name, p.default, descriptor(p)).value for p in PARAMS}


def unknown_overrides(given: Iterable[str]) -> list[str]:
    """One line per parameter given (``-p`` or a params file) that the node does not have, with a guess."""
    known = [*BY_NAME, *ROS_OWN]
    lines = []
    for name in sorted(set(given) - set(known)):
        close = difflib.get_close_matches(name, known, n=1)
        lines.append(f"'{name}' is not a parameter of {NODE_NAME}" + (f" (did you mean '{close[0]}'?)" if close
                                                                       else "") + "; ignored")
    return lines


def check_rate(rate_hz: float, command_timeout_s: float) -> str:
    """Why ``rate_hz`` cannot be the tick rate (empty: it can).

    A tick slower than the gate's command timeout would let every command time out before
    the next: the robot would stutter between each command and a zero.
    """
    p = BY_NAME["rate_hz"]
    if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz)):
        return f"rate_hz must be a number, got {rate_hz!r}"
    assert p.minimum is not None and p.maximum is not None
    if not p.minimum <= rate_hz <= p.maximum:
        return f"rate_hz {rate_hz:g} is out of range {p.range_text()} Hz"
    if 1.0 / rate_hz >= command_timeout_s:
        return (f"rate_hz {rate_hz:g} ticks every {1.0 / rate_hz:.3g} s, not within the safety command_timeout_s "
                f"({command_timeout_s:g} s): every command would time out before the next; use more than "
                f"{1.0 / command_timeout_s:g} Hz")
    return ""


def alias_vlm_profile(config: dict[str, Any], reasoner: str, source: str) -> dict[str, Any]:
    """The run config in which the trees' ``reasoner: vlm`` is the profile named ``reasoner``.

    Trees name the role (``vlm``), the operator picks the model at launch: ``-p reasoner:=local``
    points ``vlm`` at the config's ``local`` profile without editing any tree. Empty or ``vlm``:
    the config as it is; ``offline``: the geometric reasoner even when the config lacks it.
    UserError when the config has no such profile.
    """
    if not reasoner or reasoner == "vlm":
        return config
    profiles = dict(config.get("reasoners") or {})
    if reasoner == "offline" and reasoner not in profiles:
        profiles["offline"] = {"backend": "geometric"}
    if reasoner not in profiles:
        raise UserError(f"reasoner '{reasoner}' is not a profile of {source or 'the run config (none given)'}; "
                        f"profiles: {', '.join(sorted(profiles)) or 'none'}"
                        + ("" if "offline" in profiles else " (or 'offline', the geometric reasoner)"))
    profiles["vlm"] = profiles[reasoner]
    return {**config, "reasoners": profiles}


def resolve_vlm(config: dict[str, Any], reasoner: str, source: str) -> tuple[dict[str, Any], Any]:
    """The run config with ``vlm`` aliased to ``reasoner``, and the resolved ``vlm`` profile (checked)."""
    from bt_companion.reasoning.profiles import resolve_profile

    aliased = alias_vlm_profile(config, reasoner, source)
    return aliased, resolve_profile(aliased, "vlm")


class ReasonerSwitch:
    """The trees' ``vlm`` reasoner service, whose profile the ``reasoner`` parameter changes while the node runs.

    Skills keep the service they got at setup (``ReasonerService.for_context``, keyed
    ``reasoner:vlm`` in ``Context.services``). The node puts this object under that key, so it
    is that service: every attribute comes from the ``ReasonerService`` of the profile in force,
    made on first use (a tree that never asks ``vlm`` never builds a backend). :meth:`switch`
    makes the new profile's service, hands it to the skills from the next call on, and closes
    the old one; its questions start unanswered, so the geometric fallback answers (and the
    diagnostics say so) until the new backend's first answer. Call it between two ticks.
    """

    KEY = "reasoner:vlm"

    def __init__(self, context: Any, config: dict[str, Any], profile_name: str) -> None:
        self._context = context
        self._config = config
        self._service: Any = None
        self.profile_name = profile_name

    def _make(self, config: dict[str, Any]) -> Any:
        from bt_companion.reasoning.profiles import resolve_profile
        from bt_companion.reasoning.service import ReasonerService

        return ReasonerService(resolve_profile(config, "vlm"), self._context.clock,
                               reasoner_filter=getattr(self._context, "reasoner_filter", None),
                               truth=getattr(self._context, "truth", None))

    @property
    def current(self) -> Any:
        """The ReasonerService in force (made now if no one asked before)."""
        if self._service is None:
            self._service = self._make(self._config)
        return self._service

    @property
    def built(self) -> bool:
        return self._service is not None

    @property
    def config(self) -> dict[str, Any]:
        """The run config whose ``vlm`` profile is in force."""
        return self._config

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__") or name in ("_context", "_config", "_service", "profile_name"):
            raise AttributeError(name)
        return getattr(self.current, name)

    def switch(self, profile_name: str, config: dict[str, Any]) -> None:
        """Use ``config``'s ``vlm`` profile (named ``profile_name`` by the parameter) from now on.

        The new service is built before the old one closes: if building fails (an SDK missing,
        say), the exception propagates and the old profile stays in force.
        """
        new = self._make(config) if self._service is not None else None
        old, self._service = self._service, new
        self._config, self.profile_name = config, profile_name
        if old is not None:
            old.close()


class LiveParameters:
    """``rate_hz`` and ``reasoner`` changes: checked where rclpy asks (any thread), applied by the tick thread.

    ``check`` runs in the parameter callback and says why a value is refused; ``request``
    keeps an accepted one; the tick thread ``take``s them between two ticks, so a tick never
    sees its rate or its reasoner change halfway.
    """

    def __init__(self, *, command_timeout_s: float, check_reasoner: Callable[[str], str]) -> None:
        self._command_timeout_s = command_timeout_s
        self._check_reasoner = check_reasoner
        self._lock = threading.Lock()
        self._pending: dict[str, Any] = {}

    def check(self, changes: Mapping[str, Any]) -> str:
        """Why these changes are refused, all of them together (empty: accepted)."""
        reasons = []
        for name, value in changes.items():
            if name == "rate_hz":
                reasons.append(check_rate(value, self._command_timeout_s))
            elif name == "reasoner":
                reasons.append(self._check_reasoner(str(value)))
        return "; ".join(r for r in reasons if r)

    def request(self, changes: Mapping[str, Any]) -> None:
        with self._lock:
            self._pending.update({k: v for k, v in changes.items() if k in ("rate_hz", "reasoner")})

    def take(self) -> dict[str, Any]:
        """The accepted changes not applied yet (and forget them)."""
        with self._lock:
            pending, self._pending = self._pending, {}
        return pending


__all__ = ["BY_NAME", "NODE_NAME", "PARAMS", "LiveParameters", "NodeParam", "ReasonerSwitch", "alias_vlm_profile",
           "check_rate", "declare", "descriptor", "resolve_vlm", "set_result", "unknown_overrides"]
