"""The Reasoner protocol (docs/ARCHITECTURE.md, a contract) and the answers every backend returns.

A reasoner answers the two questions that need judgement: who is the companion group,
and which cell of the interaction space the robot should walk in. A VLM and the
offline geometric reasoner implement the same protocol, so the skills and the
fallback logic never care which one answered.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

from bt_companion.model import Cell, Group, Scene

if TYPE_CHECKING:
    from bt_companion.space import InteractionSpace


@dataclass(frozen=True)
class GroupAnswer:
    """A reasoner's companion group, or ``group=None`` with ``error`` saying why not.

    ``t`` is the time of the scene the answer is about (not when it arrived), so a
    consumer can judge freshness against its own clock. ``latency_s`` is measured on
    the clock that timed the request (sim time in the sim, wall time on the robot).
    """

    group: Group | None
    reasoning: str
    latency_s: float
    backend: str
    t: float
    prompt_version: str = ""
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.group is not None and self.error is None


@dataclass(frozen=True)
class CellAnswer:
    """A reasoner's chosen cell, or ``cell=None`` with ``error`` saying why not."""

    cell: Cell | None
    reasoning: str
    latency_s: float
    backend: str
    t: float
    prompt_version: str = ""
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.cell is not None and self.error is None


@runtime_checkable
class Reasoner(Protocol):
    """What every backend (geometric, openai, gemini, transformers) implements."""

    name: str

    def identify_group(self, scene: Scene, previous: Group | None) -> GroupAnswer: ...

    def select_cell(
        self, scene: Scene, group: Group, space: InteractionSpace, previous: Cell | None
    ) -> CellAnswer: ...
