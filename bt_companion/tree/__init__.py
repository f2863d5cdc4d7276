"""The tree engine: YAML loader, skill registry, skill base, runtime and clocks."""

from bt_companion.tree.clock import Clock, ManualClock, WallClock
from bt_companion.tree.context import Context
from bt_companion.tree.loader import LoadedTree, TreeLoadError, load_tree
from bt_companion.tree.registry import SkillRegistry
from bt_companion.tree.runtime import Runtime, TickStats
from bt_companion.tree.skill import Param, Skill

__all__ = [
    "Clock", "Context", "LoadedTree", "ManualClock", "Param", "Runtime", "Skill", "SkillRegistry",
    "TickStats", "TreeLoadError", "WallClock", "load_tree",
]
