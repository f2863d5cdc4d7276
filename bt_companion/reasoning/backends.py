"""Reasoner backends: one declared shape, found through the entry-point group ``bt_companion.reasoners``.

A backend is a :class:`ReasonerBackend` subclass that says, once, everything the run config
and the worker need to know about it: its options (an ``Options`` dataclass whose fields are
made with :func:`bt_companion.settings.setting`: name, type, default, range, description;
:data:`REQUIRED` as the default marks an option the profile must set), its default deadline
and re-ask period given those options, whether it runs inline on the tick, and how to build
the Reasoner from validated options. A package adds one by declaring it in its own
pyproject; nothing in bt_companion changes::

    [project.entry-points."bt_companion.reasoners"]
    echo = "my_pkg.echo:EchoBackend"

    @dataclass(frozen=True)
    class EchoOptions:
        reply: str = setting(REQUIRED, "text every answer carries as its reasoning")

    class EchoBackend(ReasonerBackend):
        '''Answers every question with the same thing.'''
        Options = EchoOptions

        def build(self, options: EchoOptions, profile: ProfileInfo) -> Reasoner:
            return EchoReasoner(options.reply)

The entry point's name is the backend's name in a profile (``{backend: echo, reply: hi}``).
Entry points are listed eagerly (cheap, no imports), so two providers of one name are refused
up front, and loaded lazily, so importing this module or resolving an ``openai`` profile never
imports google-genai or transformers (a backend's SDK is imported only when it is built).

Option values come from a user's config and may be keys pasted in the wrong place, so no
message here shows a string value: the option's name, the expected type or range and the
type of what was given; numbers are shown.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

from bt_companion.errors import ConfigError, did_you_mean
from bt_companion.plugins import PluginRegistry, Provider
from bt_companion.settings import DeclaredSetting, declared_settings, describe_declaration


class ProfileInfo(Protocol):
    """What a backend reads of the profile it is built for (a ``profiles.ReasonerProfile``)."""

    @property
    def name(self) -> str: ...


ENTRY_POINT_GROUP = "bt_companion.reasoners"

#: Profile keys that belong to the worker, not to a backend (profiles.py reads them).
WORKER_KEYS = ("backend", "deadline_s", "max_age_s", "period_s", "latency", "seed")
#: No option takes an integer this large (and ``float()`` of a 400-digit one raises).
MAX_INT = 2**63


class _Required:
    """The default of an option a profile must set."""

    def __repr__(self) -> str:
        return "REQUIRED"


#: ``setting(REQUIRED, "...")``: the option has no default; a profile without it is refused.
REQUIRED: Any = _Required()


class BackendError(ConfigError):
    """Two packages provide one backend name, or a backend plugin is broken."""


@dataclass(frozen=True)
class NoOptions:
    """The options of a backend that takes none."""


class ReasonerBackend:
    """The declaration of one reasoner backend; subclass it and register it as an entry point.

    Override what differs from these defaults: ``Options`` (a dataclass of
    :func:`~bt_companion.settings.setting` fields), ``inline`` (answer on the tick's thread:
    only for deterministic millisecond-fast reasoners), :meth:`default_deadline_s`,
    :meth:`default_period_s`, and :meth:`build` (always). The class docstring's first line is
    the backend's summary in ``bt-companion reasoners``.
    """

    #: Set by the registry from the entry point's name; a class that sets it must match.
    name: str = ""
    Options: ClassVar[type] = NoOptions
    inline: ClassVar[bool] = False

    def default_deadline_s(self, options: Any) -> float:
        """Seconds after which a request is abandoned, unless the profile sets ``deadline_s``."""
        return 6.0

    def default_period_s(self, options: Any) -> float:
        """How often the skills re-ask, unless the profile sets ``period_s``."""
        return 1.0

    def build(self, options: Any, profile: ProfileInfo) -> Any:
        """The Reasoner (``identify_group``, ``select_cell``, ``name``) for validated ``options``."""
        raise NotImplementedError(f"reasoner backend {type(self).__name__} does not define build()")

    #: The backend answers from the simulator's ground truth (the ``simulated`` VLM): it is built
    #: with :meth:`build_with_truth`, and only where the run offers the truth (``Context.truth``).
    needs_truth: ClassVar[bool] = False

    def build_with_truth(self, options: Any, profile: ProfileInfo, truth: Any) -> Any:
        """The Reasoner of a :attr:`needs_truth` backend, answering from ``truth``."""
        raise NotImplementedError(f"reasoner backend {type(self).__name__} does not define build_with_truth()")

    def default_latency(self, options: Any) -> Any:
        """The latency model (``LatencySampler``-like) of a profile that sets no ``latency``, or None.

        A simulated backend's preset sets one; real backends have none (their latency is real).
        """
        return None

    # -- declared options --------------------------------------------------------------------
    @classmethod
    def option_settings(cls) -> dict[str, DeclaredSetting]:
        """The declared options: the Options class's own first, then inherited ones (``image_px``)."""
        declared = declared_settings(cls.Options)
        order: list[str] = []
        for klass in cls.Options.__mro__:
            order.extend(n for n in vars(klass).get("__annotations__", {}) if n in declared and n not in order)
        return {n: declared[n] for n in order}

    @classmethod
    def summary(cls) -> str:
        doc = (cls.__doc__ or "").strip()
        return doc.splitlines()[0].strip() if doc else ""

    def options(self, given: Mapping[str, Any], where: str, also_allowed: Iterable[str] = ()) -> Any:
        """``given`` (a profile's own keys) checked against the declaration, as an ``Options``.

        ConfigError names ``where`` and the option: an unknown key (with a suggestion; the
        message lists ``also_allowed`` among the allowed keys), a missing required option, a
        value of the wrong type or out of range.
        """
        return self.Options(**self.checked_values(given, where, also_allowed))

    def checked_values(self, given: Mapping[str, Any], where: str, also_allowed: Iterable[str] = ()) -> dict[str, Any]:
        """The given options, each converted to its declared type; the same errors as :meth:`options`."""
        declared = self.option_settings()
        unknown = sorted(str(k) for k in given if k not in declared)
        if unknown:
            allowed = sorted({*declared, *also_allowed})
            if len(unknown) == 1:
                hint = did_you_mean(unknown[0], allowed)
            else:
                hints = [f"{k}{did_you_mean(k, allowed)}" for k in unknown if did_you_mean(k, allowed)]
                hint = f": {', '.join(hints)}" if hints else ""
            raise ConfigError(f"{where}: unknown keys {unknown} for backend {self.name}{hint}; allowed: {allowed}")
        values: dict[str, Any] = {}
        for key, decl in declared.items():
            missing = key not in given or (isinstance(given[key], str) and given[key] == "")
            if decl.default is REQUIRED and missing:
                raise ConfigError(f"{where}: backend {self.name} needs '{key}' ({decl.info.description})")
            if key in given:
                values[key] = check_value(decl, given[key], where)
        return values

    def describe(self) -> dict[str, Any]:
        """The declaration as plain data (``bt-companion reasoners --json``)."""
        return {
            "name": self.name,
            "summary": self.summary(),
            "inline": self.inline,
            "options": {k: describe_option(d) for k, d in self.option_settings().items()},
        }


# -- checking one value ------------------------------------------------------------------------
_KINDS: dict[type, str] = {float: "a number", int: "an integer", bool: "true or false", str: "a string",
                           dict: "a mapping", Mapping: "a mapping", tuple: "a list", list: "a list"}


def expected(decl: DeclaredSetting) -> str:
    """What a value of ``decl`` must be, in words: ``an integer in 64..4096``, ``a number > 0``."""
    info = decl.info
    if info.choices is not None:
        return f"one of {list(info.choices)}"
    kind = _KINDS.get(decl.base_type, getattr(decl.base_type, "__name__", "a value"))
    bounds = []
    if info.minimum is not None and info.maximum is not None:
        return f"{kind} in {info.minimum:g}..{info.maximum:g}"
    if info.above is not None:
        bounds.append(f"> {info.above:g}")
    if info.minimum is not None:
        bounds.append(f">= {info.minimum:g}")
    if info.maximum is not None:
        bounds.append(f"<= {info.maximum:g}")
    text = f"{kind} {' and '.join(bounds)}" if bounds else kind
    return f"{text} or null" if decl.nullable else text


def _shown(value: Any) -> str:
    """A value for a message: numbers and booleans as they are, anything else by its type only."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= MAX_INT:
        return "an integer out of range"
    if value is None or isinstance(value, (bool, int, float)):
        return repr(value)
    return f"a {type(value).__name__}"


def check_value(decl: DeclaredSetting, value: Any, where: str) -> Any:
    """``value`` converted to ``decl``'s type, or ConfigError naming ``where`` and the option."""
    if value is None and decl.nullable:
        return None
    bad = ConfigError(f"{where}: {decl.name} must be {expected(decl)}, got {_shown(value)}")
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= MAX_INT:
        # float() of it raises, and no option means it: say so rather than print 400 digits.
        raise ConfigError(f"{where}: {decl.name} must be {expected(decl)}, got an integer out of range")
    base = decl.base_type
    converted: Any = value
    if base is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise bad
        converted = float(value)
    elif base is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad
    elif base is bool:
        if not isinstance(value, bool):
            raise bad
    elif base is str:
        if not isinstance(value, str):
            raise bad
    elif base in (dict, Mapping):
        if not isinstance(value, Mapping):
            raise bad
        converted = dict(value)
    elif base in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise bad
        converted = base(value)
    elif base is not object and isinstance(base, type) and not isinstance(value, base):
        raise bad
    why = decl.info.problem(converted)
    if why is not None:
        hint = did_you_mean(value, [str(c) for c in decl.info.choices or ()]) if isinstance(value, str) else ""
        raise ConfigError(f"{where}: {decl.name} must be {expected(decl)}, got {_shown(value)}{hint}")
    return converted


def describe_option(decl: DeclaredSetting) -> dict[str, Any]:
    required = decl.default is REQUIRED
    return describe_declaration(getattr(decl.base_type, "__name__", str(decl.base_type)), decl.info.description,
                                decl.default, required, decl.nullable, decl.info)


# -- the registry ------------------------------------------------------------------------------
BackendProvider = Provider


class BackendRegistry(PluginRegistry["ReasonerBackend"]):
    """Backend names -> providers, with the declarations loaded on first use."""

    GROUP = ENTRY_POINT_GROUP
    KIND = "reasoner backend"
    ERROR = BackendError

    def get(self, name: Any, where: str = "reasoner") -> ReasonerBackend:
        """The declaration of backend ``name``; ConfigError (naming ``where``) if there is none."""
        if not isinstance(name, str) or name not in self.providers:
            if not self.providers:
                raise BackendError(
                    f"{where}: no reasoner backends are installed (entry-point group '{ENTRY_POINT_GROUP}' "
                    "is empty); reinstall bt_companion (pip install -e .) to register the built-in ones"
                )
            shown = repr(name) if name is None or (isinstance(name, str) and len(name) <= 40) else _shown(name)
            hint = did_you_mean(name, self.providers) if isinstance(name, str) else ""
            raise ConfigError(f"{where}: backend must be one of {self.names()} (installed), got {shown}{hint}")
        return self.load(name)

    def accept(self, name: str, loaded: Any, provider: Provider) -> ReasonerBackend:
        return _instantiate(name, loaded, provider)


def _instantiate(name: str, loaded: Any, provider: Provider) -> ReasonerBackend:
    """One instance of a backend class, after checking its declaration."""
    what = f"reasoner backend '{name}' from {provider.describe()}"
    if not (isinstance(loaded, type) and issubclass(loaded, ReasonerBackend)):
        raise BackendError(f"{what} is not a bt_companion.reasoning.backends.ReasonerBackend subclass")
    if loaded.name and loaded.name != name:
        raise BackendError(f"{what} calls itself '{loaded.name}': the entry point's name must match")
    options_cls = loaded.Options
    if not dataclasses.is_dataclass(options_cls):
        raise BackendError(f"{what}: Options must be a dataclass of setting(...) fields")
    declared = declared_settings(options_cls)
    undeclared = [f.name for f in dataclasses.fields(options_cls) if f.name not in declared]
    if undeclared:
        raise BackendError(f"{what}: options {undeclared} need setting(default, \"description\") declarations")
    clash = sorted(set(declared) & set(WORKER_KEYS))
    if clash:
        raise BackendError(f"{what}: options {clash} are profile keys of the worker; rename them")
    backend = loaded()
    backend.name = name
    return backend


_installed: BackendRegistry | None = None


def installed_backends() -> BackendRegistry:
    """The registry of every installed backend (listed once per process)."""
    global _installed
    if _installed is None:
        _installed = BackendRegistry.from_entry_points()
    return _installed


def reset_installed_backends() -> None:
    """Forget the listed backends (tests that change ``sys.path``)."""
    global _installed
    _installed = None


def get_backend(name: Any, where: str = "reasoner") -> ReasonerBackend:
    """The installed backend ``name``'s declaration; ConfigError naming ``where`` if unknown."""
    return installed_backends().get(name, where)


__all__ = [
    "ENTRY_POINT_GROUP",
    "REQUIRED",
    "WORKER_KEYS",
    "BackendError",
    "BackendProvider",
    "BackendRegistry",
    "NoOptions",
    "ProfileInfo",
    "ReasonerBackend",
    "check_value",
    "describe_option",
    "expected",
    "get_backend",
    "installed_backends",
    "reset_installed_backends",
]
