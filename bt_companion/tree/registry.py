"""The skill registry: every skill any installed package declares under one entry-point group.

A third-party package adds skills by declaring ``[project.entry-points."bt_companion.skills"]``
in its own pyproject; nothing here changes. Entry points are listed eagerly (cheap, no
imports) so that two providers of one id are refused up front, and loaded lazily, so a
broken plugin only matters to a tree that uses it.
"""

from __future__ import annotations

from typing import Any

from py_trees.ports import PortInformation

from bt_companion.errors import UserError
from bt_companion.plugins import PluginRegistry, Provider
from bt_companion.tree.skill import Param, Skill, did_you_mean

ENTRY_POINT_GROUP = "bt_companion.skills"


class RegistryError(UserError):
    """Two providers claim one skill id, or a plugin cannot be imported."""


SkillProvider = Provider  # the name this module used before the shared plugins module


class SkillRegistry(PluginRegistry[type[Skill]]):
    """Skill ids -> providers, with the classes loaded on first use."""

    GROUP = ENTRY_POINT_GROUP
    KIND = "skill"
    NAME_KIND = "skill id"
    ERROR = RegistryError

    def ids(self) -> list[str]:
        return self.names()

    def suggestion(self, skill_id: str, extra: list[str] | None = None) -> str:
        return did_you_mean(skill_id, [*self.providers, *(extra or [])])

    def get(self, skill_id: str) -> type[Skill]:
        """The skill class for ``skill_id``; RegistryError if it cannot be loaded."""
        if skill_id not in self.providers:
            raise RegistryError(f"unknown skill '{skill_id}'{self.suggestion(skill_id)}")
        return self.load(skill_id)

    def accept(self, name: str, loaded: Any, provider: Provider) -> type[Skill]:
        if not (isinstance(loaded, type) and issubclass(loaded, Skill)):
            raise RegistryError(
                f"skill '{name}' from {provider.describe()} is not a bt_companion.tree.skill.Skill subclass"
            )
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
