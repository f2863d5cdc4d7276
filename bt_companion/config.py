"""The run configuration: one YAML mapping handed to every skill as ``context.config``.

It holds what a tree must not: reasoner profiles (``reasoners:``), devices
(``control: {device: cuda}``) and the like. The sim, the evaluation commands and the ROS
node all read it through this one function so that its errors read the same everywhere.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from bt_companion.errors import UserError, did_you_mean
from bt_companion.yamlsrc import YamlSourceError, line_of, load_yaml

#: Top-level sections. A typo (``reasoner:``) would otherwise silently run offline.
SECTIONS = ("reasoners", "control", "plugins")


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
    return _plain(data)


def _plain(value: Any) -> Any:
    """Drop the line-number subclasses: consumers compare and copy plain dicts and lists."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value
