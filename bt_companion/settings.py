"""Declared settings: a config dataclass field that carries its own description and range.

Why: a core config (``MPPIConfig``, ``MotionLimits``, ``TrackerConfig``...) and the skill that
exposes it as tree parameters used to declare every name, default and range twice, and the
two drifted. A field made with :func:`setting` holds them once; the dataclass checks its
values with :func:`check_settings` in ``__post_init__``, and ``tree.skill.params_from`` turns
the same fields into the skill's ``Param`` declarations. This module is core: it imports
neither py_trees nor ROS.

    @dataclass(frozen=True)
    class MotionLimits:
        vx_max: float = setting(1.6, "forward speed limit (m/s)", above=0.0)

        def __post_init__(self) -> None:
            check_settings(self)
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass
from typing import Any

SETTING_KEY = "bt_companion.setting"


@dataclass(frozen=True)
class SettingInfo:
    """What a field declares besides its type and default."""

    description: str
    minimum: float | None = None  # value >= minimum
    maximum: float | None = None  # value <= maximum
    above: float | None = None  # value > above (an open lower bound: "positive")
    choices: tuple[Any, ...] | None = None

    def problem(self, value: Any) -> str | None:
        """Why ``value`` breaks this declaration, or None. Tuples are checked element-wise."""
        if isinstance(value, tuple):
            for item in value:
                why = self.problem(item)
                if why is not None:
                    return f"each value {why}"
            return None
        if self.choices is not None and value not in self.choices:
            return f"must be one of {list(self.choices)}"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return None
        if not math.isfinite(float(value)):
            return "must be finite"
        if self.above is not None and not value > self.above:
            return f"must be > {self.above:g}"
        if self.minimum is not None and value < self.minimum:
            return f"must be >= {self.minimum:g}"
        if self.maximum is not None and value > self.maximum:
            return f"must be <= {self.maximum:g}"
        return None


def describe_declaration(type_name: str, description: str, default: Any, required: bool, nullable: bool,
                         limits: Any) -> dict[str, Any]:
    """A declaration as plain data (for listings and schemas): skill Params and backend options alike.

    ``limits`` is anything with ``choices``, ``minimum``, ``maximum`` and ``above`` attributes
    (a ``SettingInfo`` or a ``Param``).
    """
    out: dict[str, Any] = {"type": type_name, "description": description, "required": required}
    if not required:
        out["default"] = default
    for key in ("choices", "minimum", "maximum", "above"):
        value = getattr(limits, key)
        if value is not None:
            out[key] = list(value) if key == "choices" else value
    if nullable:
        out["nullable"] = True
    return out


def setting(
    default: Any,
    description: str,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    above: float | None = None,
    choices: tuple[Any, ...] | None = None,
) -> Any:
    """A dataclass field with a default, a one-line description and an allowed range."""
    info = SettingInfo(description=description, minimum=minimum, maximum=maximum, above=above, choices=choices)
    return dataclasses.field(default=default, metadata={SETTING_KEY: info})


@dataclass(frozen=True)
class DeclaredSetting:
    """One declared field of a config class: name, Python type, default, declaration."""

    name: str
    type: Any  # the resolved annotation
    base_type: type  # the annotation without ``| None``
    nullable: bool
    default: Any
    info: SettingInfo


def declared_settings(cls: type) -> dict[str, DeclaredSetting]:
    """The fields of ``cls`` made with :func:`setting`, in declaration order."""
    hints = typing.get_type_hints(cls)
    out: dict[str, DeclaredSetting] = {}
    for f in dataclasses.fields(cls):
        info = f.metadata.get(SETTING_KEY)
        if info is None:
            continue
        hint = hints[f.name]
        base, nullable = _strip_optional(hint)
        out[f.name] = DeclaredSetting(name=f.name, type=hint, base_type=base, nullable=nullable,
                                      default=f.default, info=info)
    return out


def check_settings(obj: Any) -> None:
    """Raise ValueError naming the class, the field and the value that breaks its declaration."""
    cls = type(obj)
    for name, decl in declared_settings(cls).items():
        value = getattr(obj, name)
        if value is None:
            if decl.nullable:
                continue
            raise ValueError(f"{cls.__name__}.{name} may not be None")
        if decl.base_type is int and isinstance(value, float):  # a float count fails later, far from here
            raise ValueError(f"{cls.__name__}.{name} must be a whole number, got {value!r}")
        why = decl.info.problem(value)
        if why is not None:
            raise ValueError(f"{cls.__name__}.{name} {why}, got {value!r}")


def _strip_optional(hint: Any) -> tuple[type, bool]:
    """(the type without None, whether None is allowed) for ``X | None`` / ``Optional[X]``."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        nullable = len(args) < len(typing.get_args(hint))
        if len(args) == 1:
            return _plain(args[0]), nullable
        return object, nullable
    return _plain(hint), False


def _plain(hint: Any) -> type:
    origin = typing.get_origin(hint)
    if origin is not None:
        return origin if isinstance(origin, type) else object
    return hint if isinstance(hint, type) else object


__all__ = ["DeclaredSetting", "SettingInfo", "check_settings", "declared_settings", "describe_declaration", "setting"]
