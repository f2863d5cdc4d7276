"""The base class of every plugin skill, and the declaration of its parameters.

A skill is a py_trees 2.6 ``BehaviourWithPorts`` that also declares its constructor
parameters (``PARAMETERS``) with a type, a default and a one-line description. The
declaration lets the YAML loader check a tree before anything is built, lets
``bt-companion skills`` list every skill, and gives editors a JSON schema, all from one
source of truth in the skill's own module.

Lifecycle (py_trees' own, plus a context):
  ``__init__(name=..., **params)``  parameters validated, nothing else
  ``setup_ports(...)``              done by the loader: ports wired to blackboard keys
  ``setup(context=...)``            once per run; calls ``on_setup(context)``
  ``initialise / update / terminate`` every activation, as in py_trees
  ``shutdown()``                    once, at the end; calls ``on_shutdown()``
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any, ClassVar

from py_trees.ports import BehaviourWithPorts, PortInformation
from py_trees.ports_utils import is_instance_of_type

from bt_companion.errors import did_you_mean
from bt_companion.settings import DeclaredSetting, declared_settings, describe_declaration
from bt_companion.tree.context import Context


class _Required:
    """Sentinel for a parameter with no default."""

    def __repr__(self) -> str:
        return "<required>"


REQUIRED: Any = _Required()


class ParamError(ValueError):
    """A skill parameter is unknown, missing or of the wrong type; the message says which.

    ``key`` names the offending parameter when there is one, so the loader can give its line.
    """

    def __init__(self, message: str, key: Any = None) -> None:
        super().__init__(message)
        self.key = key


@dataclass(frozen=True)
class Param:
    """One constructor parameter of a skill: its type, default and a one-line description.

    ``type`` is one of bool, int, float, str, list, dict. An int is accepted for a float
    parameter (YAML writes ``1`` for ``1.0``); nothing else is coerced, so a typo such
    as ``"0.5"`` for a float is an error at load time rather than a surprise at run time.
    """

    type: type
    default: Any = REQUIRED
    description: str = ""
    choices: tuple[Any, ...] | None = None
    minimum: float | None = None
    maximum: float | None = None
    nullable: bool = False
    above: float | None = None  # an open lower bound: the value must be > above

    @classmethod
    def from_setting(cls, decl: DeclaredSetting, **overrides: Any) -> Param:
        """The Param for a declared config field (``bt_companion.settings``): one source."""
        ptype = decl.base_type if decl.base_type in _PARAM_TYPES else None
        if ptype is None:
            raise TypeError(f"setting '{decl.name}' of type {decl.type} cannot be a tree parameter")
        fields: dict[str, Any] = {
            "type": ptype, "default": decl.default, "description": decl.info.description,
            "choices": decl.info.choices, "minimum": decl.info.minimum, "maximum": decl.info.maximum,
            "above": decl.info.above, "nullable": decl.nullable,
        }
        fields.update(overrides)
        return cls(**fields)

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def convert(self, name: str, value: Any) -> Any:
        """Return ``value`` as this parameter's type, or raise ParamError saying why not."""
        if value is None:
            if self.nullable:
                return None
            raise ParamError(f"parameter '{name}' may not be null (expected {self.type.__name__})")
        if _out_of_range(value):
            raise ParamError(f"parameter '{name}' is out of range, got an integer of about {_digits(value)} digits")
        converted = _convert_literal(value, self.type)
        if converted is _NO_CONVERSION:
            raise ParamError(
                f"parameter '{name}' expects {self.type.__name__}, got {type(value).__name__} {value!r}"
            )
        if self.choices is not None and converted not in self.choices:
            raise ParamError(
                f"parameter '{name}' must be one of {list(self.choices)}, got {value!r}"
            )
        if isinstance(converted, (int, float)) and not isinstance(converted, bool):
            if not math.isfinite(float(converted)):
                raise ParamError(f"parameter '{name}' must be finite, got {value!r}")
            if self.above is not None and not converted > self.above:
                raise ParamError(f"parameter '{name}' must be > {self.above:g}, got {value!r}")
            if self.minimum is not None and converted < self.minimum:
                raise ParamError(f"parameter '{name}' must be >= {self.minimum}, got {value!r}")
            if self.maximum is not None and converted > self.maximum:
                raise ParamError(f"parameter '{name}' must be <= {self.maximum}, got {value!r}")
        return converted


    def describe(self) -> dict[str, Any]:
        """The declaration as plain data: what ``bt-companion skills`` prints and the schema maps."""
        return describe_declaration(self.type.__name__, self.description, self.default, self.required,
                                    self.nullable, self)


_PARAM_TYPES = (bool, int, float, str, list, dict)
_NO_CONVERSION: Any = object()
#: Integers beyond this are no parameter's value (and do not fit a float: ``float(10**400)`` raises).
_MAX_INT = 2**63


def _out_of_range(value: Any) -> bool:
    """An integer literal too large for any parameter or port (YAML reads 400-digit integers)."""
    return isinstance(value, int) and not isinstance(value, bool) and abs(value) >= _MAX_INT


def _digits(value: int) -> int:
    """Decimal digits of a huge integer without ``str()`` (which refuses over 4300 digits)."""
    return int(value.bit_length() * math.log10(2)) + 1


def convert_params(declared: dict[str, Param], given: dict[str, Any]) -> dict[str, Any]:
    """Check ``given`` against ``declared``; every parameter with defaults filled.

    The one rule for skills and for built-in composites alike; a ParamError carries the
    offending ``key`` so the loader can point at its line.
    """
    for key in given:
        if key not in declared:
            raise ParamError(f"unknown parameter '{key}'{did_you_mean(str(key), [str(k) for k in declared])}",
                             key=key)
    values: dict[str, Any] = {}
    for key, spec in declared.items():
        if key in given:
            try:
                values[key] = spec.convert(key, given[key])
            except ParamError as exc:
                raise ParamError(str(exc), key=key) from None
        elif spec.required:
            raise ParamError(f"missing required parameter '{key}' ({spec.description})")
        else:
            values[key] = spec.default
    return values


def params_from(
    config_cls: type,
    *,
    only: tuple[str, ...] | None = None,
    exclude: tuple[str, ...] = (),
    prefix: str = "",
    names: dict[str, str] | None = None,
    overrides: dict[str, dict[str, Any]] | None = None,
) -> dict[str, Param]:
    """A skill's Params for the declared fields of a core config class.

    The name, default, range and description come from the field (``settings.setting``),
    so they exist once; ``prefix`` namespaces them (``costmap_`` + ``size_m``), ``names``
    gives a field another parameter name (``cell_m`` -> ``cluster_tolerance_m``), and
    ``overrides`` changes a Param attribute where the skill means something else by it.
    """
    overrides = overrides or {}
    names = names or {}
    out: dict[str, Param] = {}
    for name, decl in declared_settings(config_cls).items():
        if (only is not None and name not in only) or name in exclude:
            continue
        out[names.get(name, prefix + name)] = Param.from_setting(decl, **overrides.get(name, {}))
    missing = set(only or ()) - set(declared_settings(config_cls))
    if missing:
        raise TypeError(f"{config_cls.__name__} declares no settings {sorted(missing)}")
    return out


def config_from(config_cls: type, params: Any, *, prefix: str = "", names: dict[str, str] | None = None,
                **extra: Any) -> Any:
    """Build ``config_cls`` from a skill's params (the fields ``params_from`` exposed) plus ``extra``.

    ``prefix`` and ``names`` as given to ``params_from``. A ValueError from the config's own
    checks is a ParamError naming the parameter's value.
    """
    names = names or {}
    values = dict(extra)
    for name in declared_settings(config_cls):
        key = names.get(name, prefix + name)
        if name not in values and hasattr(params, key):
            values[name] = getattr(params, key)
    try:
        return config_cls(**values)
    except ValueError as exc:
        raise ParamError(str(exc)) from None


def _convert_literal(value: Any, target: Any) -> Any:
    """Convert a YAML literal to ``target``; ``_NO_CONVERSION`` when it does not fit.

    Shared by parameters and by literal port values, so both follow one rule.
    """
    if target is Any or target is object:
        return value
    if target is bool:
        return value if isinstance(value, bool) else _NO_CONVERSION
    if _out_of_range(value):
        return _NO_CONVERSION
    if target is int:
        return value if isinstance(value, int) and not isinstance(value, bool) else _NO_CONVERSION
    if target is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        return _NO_CONVERSION
    if target is str:
        return value if isinstance(value, str) else _NO_CONVERSION
    if target is tuple:
        return tuple(value) if isinstance(value, (list, tuple)) else _NO_CONVERSION
    if target is list:
        return list(value) if isinstance(value, (list, tuple)) else _NO_CONVERSION
    if isinstance(target, type) and isinstance(value, target):
        return value
    return _NO_CONVERSION


def convert_port_literal(value: Any, target: Any) -> Any:
    """Public form of the literal rule for port values; raises ValueError when it does not fit."""
    converted = _convert_literal(value, target)
    if converted is _NO_CONVERSION:
        name = getattr(target, "__name__", str(target))
        if _out_of_range(value):
            raise ValueError(f"expects {name}, got an integer of about {_digits(value)} digits")
        raise ValueError(f"expects {name}, got {type(value).__name__} {value!r}")
    return converted


class Skill(BehaviourWithPorts):
    """Base of every plugin skill: typed ports, declared parameters, a run context."""

    PARAMETERS: ClassVar[dict[str, Param]] = {}

    def __init__(self, name: str | None = None, **params: Any) -> None:
        super().__init__(name=name or type(self).__name__)
        self.params = SimpleNamespace(**self.validate_params(params))
        self.context: Context | None = None

    # -- declaration ---------------------------------------------------------------
    @classmethod
    def validate_params(cls, given: dict[str, Any]) -> dict[str, Any]:
        """Check ``given`` against PARAMETERS; return every parameter with defaults filled."""
        return convert_params(cls.PARAMETERS, given)

    @classmethod
    def summary(cls) -> str:
        """The first line of the class docstring: what ``bt-companion skills`` shows."""
        doc = (cls.__doc__ or "").strip()
        return doc.splitlines()[0] if doc else ""

    # -- lifecycle -----------------------------------------------------------------
    def setup(self, **kwargs: Any) -> None:
        """Keep the run context and let the skill prepare with it (py_trees' setup)."""
        context = kwargs.get("context")
        if context is None:
            raise RuntimeError(f"{self.name}: setup() needs context=Context(...)")
        self.context = context
        self.on_setup(context)

    def on_setup(self, context: Context) -> None:
        """Override: acquire what the skill needs from the context (io, clock, config)."""

    def shutdown(self) -> None:
        self.on_shutdown()

    def on_shutdown(self) -> None:
        """Override: release what ``on_setup`` acquired."""

    # -- helpers -------------------------------------------------------------------
    @property
    def clock(self):
        if self.context is None:
            raise RuntimeError(f"{self.name}: used before setup(context=...)")
        return self.context.clock

    def read_input(self, port: str, default: Any = None) -> Any:
        """``get_input`` that returns ``default`` instead of raising when no data is there yet.

        Skills read ports every tick, and "nothing there yet" is an expected state at start
        up, not an error; py_trees' ``get_input`` raises NoDataAvailable for it.
        """
        # One blackboard lookup, then get_input's checks on the value read: ``exists`` and
        # ``get_input`` would look the key up three times (each through the client's access
        # checks), and skills read ~25 ports a tick.
        try:
            value = self.blackboard_client.get(port)  # AttributeError if not registered, as ``exists`` raised
        except KeyError:
            info = self.input_ports()[port]
            return info.default_value if info.has_default else default
        ports = self.input_ports()
        if port not in ports:
            raise KeyError(f"{self.name}: Input port '{port}' not defined.")
        if value is None:  # py_trees 2.6 refuses a key that holds None: "nothing there" too
            return default
        port_type = ports[port].data_type
        if not is_instance_of_type(value, port_type):
            raise TypeError(f"{self.name}: Value '{value}' is not of type {port_type}, but {type(value)}")
        return value


__all__ = [
    "REQUIRED", "Param", "ParamError", "PortInformation", "Skill", "config_from", "convert_params",
    "convert_port_literal", "did_you_mean", "params_from",
]
