"""Entry-point plugins: the one way skills and reasoner backends from any package are found.

Both registries (``tree.registry`` for skills, ``reasoning.backends`` for reasoner backends)
list their group eagerly -- cheap, no imports -- so two packages claiming one name are
refused up front, and load a plugin lazily, so a broken one only matters to whoever uses it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import metadata
from typing import Any, ClassVar, Generic, Self, TypeVar

T = TypeVar("T")


@dataclass(frozen=True)
class Provider:
    """Where a plugin name comes from: the entry point's target and its distribution."""

    name: str
    target: str
    distribution: str

    def describe(self) -> str:
        return f"'{self.target}' (package {self.distribution})"

    @classmethod
    def in_process(cls, name: str, obj: Any) -> Provider:
        """A provider for a class handed over directly (tests, embedding), not installed."""
        return cls(name, f"{obj.__module__}:{obj.__qualname__}", "<in-process>")


def scan_entry_points(
    group: str, *, kind: str, error: type[Exception]
) -> tuple[dict[str, Provider], dict[str, metadata.EntryPoint]]:
    """Every entry point of ``group`` by name; ``error`` when two distributions claim one name.

    ``kind`` names the plugin in the message ("skill id", "reasoner backend"). The same
    target seen twice (an editable install and a colcon install on one path) is one provider.
    """
    providers: dict[str, Provider] = {}
    eps: dict[str, metadata.EntryPoint] = {}
    for ep in metadata.entry_points(group=group):
        dist = ep.dist.name if ep.dist is not None else "<unknown>"
        provider = Provider(ep.name, ep.value, dist)
        existing = providers.get(ep.name)
        if existing is not None:
            if existing.target == provider.target:
                continue
            raise error(
                f"{kind} '{ep.name}' is provided twice: by {existing.describe()} "
                f"and by {provider.describe()}; uninstall one or rename its entry point"
            )
        providers[ep.name] = provider
        eps[ep.name] = ep
    return providers, eps


def load_entry_point(ep: metadata.EntryPoint, provider: Provider, *, kind: str, error: type[Exception]) -> Any:
    """Import the plugin; its import error is reported with its name, as ``error``."""
    try:
        return ep.load()
    except Exception as exc:  # a plugin's import error is its bug, reported with its name
        raise error(f"{kind} '{provider.name}' from {provider.describe()} failed to import: "
                    f"{type(exc).__name__}: {exc}") from None


class PluginRegistry(ABC, Generic[T]):
    """Names -> providers of one entry-point group, each plugin imported and checked on first use.

    A subclass says which group (``GROUP``), what its plugins are called in messages
    (``KIND``), its error class (``ERROR``) and how a loaded object is checked and turned into
    what the registry hands out (``accept``).
    """

    GROUP: ClassVar[str]
    KIND: ClassVar[str]
    NAME_KIND: ClassVar[str | None] = None  # how a duplicated name is called, if not KIND ("skill id")
    ERROR: ClassVar[type[Exception]]

    def __init__(self, providers: Mapping[str, Provider],
                 entry_points: Mapping[str, metadata.EntryPoint] | None = None) -> None:
        self.providers: dict[str, Provider] = dict(providers)
        self._entry_points: dict[str, metadata.EntryPoint] = dict(entry_points or {})
        self._loaded: dict[str, T] = {}

    @classmethod
    def from_entry_points(cls, group: str | None = None) -> Self:
        providers, eps = scan_entry_points(group or cls.GROUP, kind=cls.NAME_KIND or cls.KIND, error=cls.ERROR)
        return cls(providers, eps)

    @classmethod
    def from_classes(cls, classes: Mapping[str, Any]) -> Self:
        """A registry of given classes (tests, embedding) without entry points."""
        registry = cls({k: Provider.in_process(k, c) for k, c in classes.items()})
        for name, obj in classes.items():
            registry._loaded[name] = registry.accept(name, obj, registry.providers[name])
        return registry

    def extend(self, other: PluginRegistry[T]) -> None:
        """Add another registry's plugins (its names win): installed skills plus a test's own."""
        self.providers.update(other.providers)
        self._entry_points.update(other._entry_points)
        self._loaded.update(other._loaded)

    def names(self) -> list[str]:
        return sorted(self.providers)

    def __contains__(self, name: object) -> bool:
        return name in self.providers

    def load(self, name: str) -> T:
        """The plugin ``name`` (a known one), imported and checked once."""
        if name in self._loaded:
            return self._loaded[name]
        provider = self.providers[name]
        loaded = load_entry_point(self._entry_points[name], provider, kind=self.KIND, error=self.ERROR)
        value = self.accept(name, loaded, provider)
        self._loaded[name] = value
        return value

    @abstractmethod
    def accept(self, name: str, loaded: Any, provider: Provider) -> T:
        """Check what the entry point gave and return what the registry hands out; ``ERROR`` if unfit."""


__all__ = ["PluginRegistry", "Provider", "load_entry_point", "scan_entry_points"]
