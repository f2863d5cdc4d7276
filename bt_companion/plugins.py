"""Entry-point plugins: the one way skills and reasoner backends from any package are found.

Both registries (``tree.registry`` for skills, ``reasoning.backends`` for reasoner backends)
list their group eagerly -- cheap, no imports -- so two packages claiming one name are
refused up front, and load a plugin lazily, so a broken one only matters to whoever uses it.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import metadata
from typing import Any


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


__all__ = ["Provider", "load_entry_point", "scan_entry_points"]
