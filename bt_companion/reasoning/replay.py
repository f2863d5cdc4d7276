"""Recorded reasoner answers, played back: what ``bt-companion replay`` feeds a re-run.

A decision log holds, per question, every ``ask`` and what came of it (an ``answer``, a
``reject`` with its reason, or nothing: a deadline passed). :func:`outcomes_from_log` pairs
them up in order (one request is in flight per question, so outcomes follow asks), and
:class:`ReplayReasoner` answers the i-th question with the i-th recorded outcome, while
:class:`ReplayLatency` releases it after the delay it took in the recorded run. The re-run
then sees the same answers at the same times as the original, without the VLM, so any
difference in the decisions is the code's, not the model's.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from bt_companion.model import Cell, Group, Scene
from bt_companion.reasoning.base import CellAnswer, GroupAnswer

QUESTIONS = ("group", "cell")
NEVER_S = 1.0e6  # a request the recorded run never got an answer for: released after every deadline


@dataclass(frozen=True)
class Outcome:
    """What one recorded request came to."""

    question: str
    delay_s: float  # from the ask to the answer (or the rejection) on the run clock
    ok: bool
    members: tuple[int, ...] | None = None
    cell: tuple[int, int] | None = None
    reasoning: str = ""
    error: str | None = None


def outcomes_from_log(entries: Iterable[Mapping[str, Any]], profile: str) -> dict[str, list[Outcome]]:
    """Per question, the outcome of each ``ask`` to ``profile``, in order."""
    out: dict[str, list[Outcome]] = {q: [] for q in QUESTIONS}
    open_ask: dict[str, float | None] = {q: None for q in QUESTIONS}
    for e in entries:
        q = e.get("question")
        if q not in out:
            continue
        kind = e["kind"]
        if kind == "ask":
            if e.get("profile") != profile:
                continue
            if open_ask[q] is not None:  # the previous request never came back
                out[q].append(Outcome(question=q, delay_s=NEVER_S, ok=False, error="no answer"))
            open_ask[q] = float(e["t"])
        elif kind in ("answer", "reject") and not e.get("partial") and open_ask[q] is not None:
            asked = open_ask[q]
            assert asked is not None
            delay = max(0.0, float(e["t"]) - asked)
            if kind == "answer":
                members = tuple(e["members"]) if e.get("members") is not None else None
                cell = tuple(e["cell"]) if e.get("cell") is not None else None
                out[q].append(Outcome(question=q, delay_s=delay, ok=True, members=members,
                                      cell=cell if cell is None else (int(cell[0]), int(cell[1])),
                                      reasoning=str(e.get("reasoning", ""))))
            else:
                reason = str(e.get("reason", "rejected"))
                # a missed deadline is the channel's own verdict: let it reach the deadline again
                late = reason.startswith("deadline")
                out[q].append(Outcome(question=q, delay_s=NEVER_S if late else delay, ok=False, error=reason))
            open_ask[q] = None
    for q in QUESTIONS:
        if open_ask[q] is not None:
            out[q].append(Outcome(question=q, delay_s=NEVER_S, ok=False, error="no answer"))
    return out


class ReplayReasoner:
    """Answers each question with the next recorded outcome; an error once they run out."""

    def __init__(self, outcomes: Mapping[str, list[Outcome]], name: str = "replay") -> None:
        self.name = name
        self._outcomes = {q: list(outcomes.get(q, [])) for q in QUESTIONS}
        self._next = {q: 0 for q in QUESTIONS}

    def _take(self, question: str) -> Outcome | None:
        i = self._next[question]
        self._next[question] = i + 1
        items = self._outcomes[question]
        return items[i] if i < len(items) else None

    def identify_group(self, scene: Scene, previous: Group | None) -> GroupAnswer:
        o = self._take("group")
        if o is None or not o.ok or o.members is None:
            return GroupAnswer(None, "", 0.0, self.name, scene.t, error=_error(o))
        return GroupAnswer(Group(frozenset(o.members), t=scene.t), o.reasoning, o.delay_s, self.name, scene.t)

    def select_cell(self, scene: Scene, group: Group, space: Any, previous: Cell | None) -> CellAnswer:
        o = self._take("cell")
        if o is None or not o.ok or o.cell is None:
            return CellAnswer(None, "", 0.0, self.name, scene.t, error=_error(o))
        row, col = o.cell
        if not (1 <= row <= space.n_rows and 1 <= col <= space.n_cols):
            return CellAnswer(None, "", 0.0, self.name, scene.t,
                              error=f"out_of_grid: replayed cell ({row}, {col}) is outside the grid")
        return CellAnswer(space.cell(row, col), o.reasoning, o.delay_s, self.name, scene.t)


def _error(o: Outcome | None) -> str:
    return "replay: no more recorded answers" if o is None else (o.error or "no answer")


class ReplayLatency:
    """A latency model that gives each request the delay its recorded counterpart took."""

    def __init__(self, outcomes: list[Outcome]) -> None:
        self._delays = [o.delay_s for o in outcomes]
        self._i = 0

    @property
    def mean(self) -> float:
        finite = [d for d in self._delays if d < NEVER_S]
        return float(np.mean(finite)) if finite else 0.0

    def sample(self, rng: np.random.Generator) -> float:
        i, self._i = self._i, self._i + 1
        return self._delays[i] if i < len(self._delays) else 0.0




class ReplayFilter:
    """A ``ReasonerFilter`` that puts recorded answers in place of the named profiles' reasoners."""

    def __init__(self, outcomes_by_profile: Mapping[str, Mapping[str, list[Outcome]]]) -> None:
        self._outcomes = {p: dict(o) for p, o in outcomes_by_profile.items()}

    def reasoner(self, profile: Any, reasoner: Any) -> Any:
        outcomes = self._outcomes.get(profile.name)
        return reasoner if outcomes is None else ReplayReasoner(outcomes, name=f"replay:{profile.name}")

    def latency(self, profile: Any, question: str, latency: Any) -> Any:
        outcomes = self._outcomes.get(profile.name)
        return latency if outcomes is None else ReplayLatency(outcomes.get(question, []))


__all__ = ["NEVER_S", "Outcome", "ReplayFilter", "ReplayLatency", "ReplayReasoner", "outcomes_from_log"]
