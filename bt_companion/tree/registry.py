"""The skill registry: every skill any installed package declares under one entry-point group.

A third-party package adds skills by declaring ``[project.entry-points."bt_companion.skills"]``
in its own pyproject; nothing here changes. Entry points are listed eagerly (cheap, no
imports) so that two providers of one id are refused up front, and loaded lazily, so a
broken plugin only matters to a tree that uses it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import metadata
from typing import Any

from py_trees.ports import PortInformation

from bt_companion.errors import UserError
from bt_companion.tree.skill import Param, Skill, did_you_mean

ENTRY_POINT_GROUP = "bt_companion.skills"


class RegistryError(UserError):
    """Two providers claim one skill id, or a plugin cannot be imported."""


@dataclass(frozen=True)
class SkillProvider:
    """Where a skill id comes from: the entry point's target and its distribution."""

    skill_id: str
    target: str
    distribution: str

    def describe(self) -> str:
        return f"'{self.target}' (package {self.distribution})"


@dataclass
class SkillRegistry:
    """Skill ids -> providers, with the classes loaded on first use."""

    providers: dict[str, SkillProvider]
    _entry_points: dict[str, metadata.EntryPoint] = field(default_factory=dict, repr=False)
    _loaded: dict[str, type[Skill]] = field(default_factory=dict, repr=False)

    @classmethod
    def from_entry_points(cls, group: str = ENTRY_POINT_GROUP) -> SkillRegistry:
        providers: dict[str, SkillProvider] = {}
        eps: dict[str, metadata.EntryPoint] = {}
        for ep in metadata.entry_points(group=group):
            dist = ep.dist.name if ep.dist is not None else "<unknown>"
            provider = SkillProvider(ep.name, ep.value, dist)
            existing = providers.get(ep.name)
            if existing is not None:
                if existing.target == provider.target:
                    continue  # the same package seen twice on sys.path (editable + colcon)
                raise RegistryError(
                    f"skill id '{ep.name}' is provided twice: by {existing.describe()} "
                    f"and by {provider.describe()}; uninstall one or rename its entry point"
                )
            providers[ep.name] = provider
            eps[ep.name] = ep
        return cls(providers=providers, _entry_points=eps)

    @classmethod
    def from_classes(cls, classes: dict[str, type[Skill]]) -> SkillRegistry:
        """A registry of given classes (tests, embedding) without entry points."""
        registry = cls(
            providers={
                k: SkillProvider(k, f"{c.__module__}:{c.__qualname__}", "<in-process>") for k, c in classes.items()
            }
        )
        registry._loaded.update(classes)
        return registry

    def ids(self) -> list[str]:
        return sorted(self.providers)

    def __contains__(self, skill_id: object) -> bool:
        return skill_id in self.providers

    def suggestion(self, skill_id: str, extra: list[str] | None = None) -> str:
        return did_you_mean(skill_id, [*self.providers, *(extra or [])])

    def get(self, skill_id: str) -> type[Skill]:
        """The skill class for ``skill_id``; RegistryError if it cannot be loaded."""
        if skill_id in self._loaded:
            return self._loaded[skill_id]
        provider = self.providers.get(skill_id)
        if provider is None:
            raise RegistryError(f"unknown skill '{skill_id}'{self.suggestion(skill_id)}")
        try:
            loaded: Any = self._entry_points[skill_id].load()
        except Exception as exc:  # a plugin's import error is its bug, reported with its name
            raise RegistryError(
                f"skill '{skill_id}' from {provider.describe()} failed to import: {type(exc).__name__}: {exc}"
            ) from None
        if not (isinstance(loaded, type) and issubclass(loaded, Skill)):
            raise RegistryError(
                f"skill '{skill_id}' from {provider.describe()} is not a bt_companion.tree.skill.Skill subclass"
            )
        self._loaded[skill_id] = loaded
        return loaded


def _type_name(t: Any) -> str:
    return getattr(t, "__name__", None) or str(t)


def describe_port(info: PortInformation) -> dict[str, Any]:
    out: dict[str, Any] = {"type": _type_name(info.data_type), "required": info.required,
                           "description": info.description}
    if info.has_default:
        out["default"] = repr(info.default_value)
    return out


def describe_param(spec: Param) -> dict[str, Any]:
    return spec.describe()


def describe_skill(skill_id: str, cls: type[Skill], provider: SkillProvider) -> dict[str, Any]:
    """Everything ``bt-companion skills`` prints about one skill."""
    return {
        "id": skill_id,
        "summary": cls.summary(),
        "provider": provider.target,
        "package": provider.distribution,
        "inputs": {k: describe_port(v) for k, v in cls.input_ports().items()},
        "outputs": {k: describe_port(v) for k, v in cls.output_ports().items()},
        "parameters": {k: describe_param(v) for k, v in cls.PARAMETERS.items()},
    }
