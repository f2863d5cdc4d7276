"""The decision log: what the robot decided and why, one JSON object a line (``decisions.jsonl``).

Every episode and every ROS run writes one. A line has at least ``t`` (the run clock, s) and
``kind``, one of :data:`KINDS`:

* ``ask`` -- a question went to a reasoner (``question``, ``profile``, ``scene_t``);
* ``answer`` -- an answer arrived (``question``, ``backend``, ``latency_s``, ``members`` or
  ``cell``, ``reasoning``: the model's own text);
* ``reject`` -- an answer was not used (``question``, ``reason``);
* ``fallback_on`` / ``fallback_off`` -- a fallback engaged or released (``question``, ``source``);
* ``membership`` -- a member left or joined (``change``, ``ids``, ``seen_t``);
* ``gate`` -- the command gate changed a command (``rule``, ``before``, ``after``);
* ``stop`` -- the robot was stopped (``reason``).

The first line of an episode's log is a header (``kind: episode``) with what is needed to run
it again (scenario, seed, tree, perception, rate); ``bt-companion replay`` reads it. Lines are
written as they happen and flushed, so a crash leaves a readable log. Nothing secret is ever
written: answers carry the model's text, never a key or a URL.

Core: imports neither py_trees nor ROS. Skills find the run's log in ``context.services``
under :data:`SERVICE_KEY` (front ends put it there); with none, :class:`NullDecisionLog`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import IO, Any

from bt_companion.errors import UserError

KINDS = ("episode", "ask", "answer", "reject", "fallback_on", "fallback_off", "membership", "gate", "stop")
SERVICE_KEY = "decisions"
MAX_TEXT = 2000  # a model's reasoning text is cut here: a log line must stay readable


def _plain(value: Any) -> Any:
    """JSON-ready: sets and tuples as sorted lists, non-finite numbers as null, text cut."""
    if isinstance(value, (set, frozenset)):
        return sorted(_plain(v) for v in value)
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, bool) or value is None or isinstance(value, int):
        return value
    if isinstance(value, float):
        return round(value, 6) if math.isfinite(value) else None
    if isinstance(value, str):
        return value if len(value) <= MAX_TEXT else value[:MAX_TEXT] + "..."
    if hasattr(value, "item"):  # numpy scalars
        return _plain(value.item())
    return str(value)


class DecisionLog:
    """Append decisions to a JSONL file (or only keep them, with ``path=None``)."""

    def __init__(self, path: str | Path | None = None, keep: bool = True) -> None:
        self.path = Path(path) if path is not None else None
        self.entries: list[dict[str, Any]] = []
        self._keep = keep
        self._file: IO[str] | None = None
        if self.path is not None:
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._file = self.path.open("w", encoding="utf-8")
            except OSError as exc:
                raise UserError(f"cannot write the decision log {self.path}: {exc.strerror or exc}") from None

    def record(self, t: float, kind: str, **fields: Any) -> None:
        if kind not in KINDS:
            raise ValueError(f"unknown decision kind {kind!r}; kinds: {', '.join(KINDS)}")
        entry = {"t": _plain(float(t)), "kind": kind, **{k: _plain(v) for k, v in fields.items()}}
        if self._keep:
            self.entries.append(entry)
        if self._file is not None:
            self._file.write(json.dumps(entry, sort_keys=False) + "\n")
            self._file.flush()

    def count(self, kind: str) -> int:
        return sum(1 for e in self.entries if e["kind"] == kind)

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


class NullDecisionLog(DecisionLog):
    """Records nothing: for runs and tests without a log."""

    def __init__(self) -> None:
        super().__init__(None, keep=False)

    def record(self, t: float, kind: str, **fields: Any) -> None:
        return None


def read_decisions(path: str | Path) -> list[dict[str, Any]]:
    """The entries of a decision log; ValueError naming the line for a line that is not a decision."""
    out: list[dict[str, Any]] = []
    with Path(path).open(encoding="utf-8", errors="strict") as fh:
        for n, line in enumerate(fh, start=1):
            if not line.strip():
                continue
            try:
                entry = json.loads(line)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}:{n}: not a JSON object ({exc.msg})") from None
            if not isinstance(entry, dict) or "t" not in entry or entry.get("kind") not in KINDS:
                raise ValueError(f"{path}:{n}: a decision needs 't' and a 'kind' from {list(KINDS)}")
            out.append(entry)
    return out


def log_of(services: dict[str, Any]) -> DecisionLog:
    """The run's decision log from a context's services, or a null one."""
    log = services.get(SERVICE_KEY)
    return log if isinstance(log, DecisionLog) else NullDecisionLog()


__all__ = ["KINDS", "SERVICE_KEY", "DecisionLog", "NullDecisionLog", "log_of", "read_decisions"]
