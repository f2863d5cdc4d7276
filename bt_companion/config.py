"""The run configuration: one YAML mapping handed to every skill as ``context.config``.

It holds what a tree must not: reasoner profiles (``reasoners:``), devices
(``control: {device: cuda}``), the robot's safety limits (``safety:``, the command gate's
``control.gate.GateConfig`` fields: a tree may tighten them, never loosen them) and the like.
The sim, the evaluation commands and the ROS node all read it through this one function so
that its errors read the same everywhere; ``control_device`` and ``control.gate.safety_config``
check a config built in code the same way.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from bt_companion.control.gate import SECTION as SAFETY
from bt_companion.control.gate import gate_config_from
from bt_companion.errors import ConfigError, UserError, did_you_mean
from bt_companion.yamlsrc import YamlSourceError, line_of, load_yaml

#: Top-level sections. A typo (``reasoner:``) would otherwise silently run offline.
SECTIONS = ("reasoners", "control", SAFETY, "plugins")

#: The keys of ``control:`` and their types.
CONTROL_KEYS: dict[str, type] = {"device": str}


def load_run_config(path: str | Path | None) -> dict[str, Any]:
    """The config at ``path`` as a plain dict; ``{}`` for no path or an empty file."""
    if path is None or str(path) == "":
        return {}
    try:
        data = load_yaml(path)
    except YamlSourceError as exc:
        raise UserError(f"run config: {exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise UserError(f"{path}: a run configuration must be a mapping (e.g. with 'reasoners:')")
    for key in data:
        if key not in SECTIONS:
            raise UserError(f"{path}:{line_of(data, key)}: unknown section '{key}'{did_you_mean(str(key), SECTIONS)}; "
                            f"sections: {', '.join(SECTIONS)} (a plugin's own settings go under 'plugins:')")
    for key in ("reasoners", "plugins"):
        if data.get(key) is not None and not isinstance(data[key], dict):
            raise UserError(f"{path}:{line_of(data, key)}: {key}: must be a mapping, got {_kind(data[key])}")
    if "control" in data:
        _check_control(data["control"], lambda k: f"{path}:{line_of(data['control'], k, line_of(data, 'control'))}")
    if SAFETY in data:
        section = data[SAFETY]
        gate_config_from(section, str(path),
                         line=lambda k: line_of(section, k, line_of(data, SAFETY)) if k else line_of(data, SAFETY))
    return _plain(data)


def control_device(config: Mapping[str, Any] | None) -> str:
    """``control.device`` of a run config (``cpu`` when unset); ConfigError when the section is malformed."""
    section = (config or {}).get("control")
    _check_control(section, lambda k: "run config")
    return str((section or {}).get("device", "cpu"))


def _check_control(section: Any, where: Any) -> None:
    """``control:`` is a mapping of CONTROL_KEYS with values of their types; ``where(key)`` prefixes errors."""
    if section is None:
        return
    if not isinstance(section, Mapping):
        raise ConfigError(f"{where(None)}: control: must be a mapping (e.g. {{device: cuda}}), got {_kind(section)}")
    for key, value in section.items():
        if key not in CONTROL_KEYS:
            raise ConfigError(f"{where(key)}: control: unknown key '{key}'{did_you_mean(str(key), CONTROL_KEYS)}; "
                              f"keys: {', '.join(CONTROL_KEYS)}")
        want = CONTROL_KEYS[key]
        if not isinstance(value, want) or isinstance(value, bool):
            raise ConfigError(f"{where(key)}: control.{key}: must be a {want.__name__}, got {_kind(value)}")


def _kind(value: Any) -> str:
    return f"{type(value).__name__} {value!r}" if isinstance(value, (bool, int, float, str)) else type(value).__name__


def _plain(value: Any) -> Any:
    """Drop the line-number subclasses: consumers compare and copy plain dicts and lists."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value
