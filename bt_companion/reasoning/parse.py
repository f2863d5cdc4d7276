"""Strict parsing of VLM answers: JSON (bare or in one fenced block), checked against the scene.

A VLM's answer is untrusted text. It is used only if it is a JSON object with the expected
fields and types, its IDs are live tracks and its cell lies in the grid and is safe.
Anything else raises :class:`AnswerRejected` with a short machine-readable ``reason``
(counted by :class:`RejectionCounter`, so a run can report *why* a model failed, not just
how often) and a human-readable ``detail`` for the log. Nothing is coerced: ``"3"`` is
not the integer 3, and a float row is not a row, because a model that cannot follow the
format is not trusted to have followed the reasoning either.
"""

from __future__ import annotations

import json
import re
import threading
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Protocol

from bt_companion.model import Cell, Group

# Reasons an answer is rejected; the worker, the metrics and the tests refer to these names.
REASONS = (
    "empty",          # no text at all
    "too_long",       # longer than MAX_ANSWER_CHARS: garbage, not an answer
    "not_json",       # neither a JSON object nor exactly one fenced JSON block
    "not_object",     # JSON, but not an object
    "duplicate_key",  # a key given twice in one object: which one the model meant is unknown
    "missing_field",  # a required key is absent
    "unknown_field",  # a key the schema does not have
    "bad_type",       # a field of the wrong type (e.g. "3" for 3, 2.0 for 2)
    "empty_group",    # no members
    "duplicate_id",   # the same ID twice
    "unknown_id",     # an ID that is not a live track
    "out_of_grid",    # row/col outside 1..M / 1..N
    "unsafe_cell",    # a cell the interaction space marks unsafe
    "stale_grid",     # the grid changed shape since the question was asked
    "transport",      # the request itself failed (HTTP error, timeout, SDK error)
    "deadline",       # no answer within the worker's deadline
)

_FENCE = re.compile(r"```[ \t]*(?:json|JSON)?[ \t]*\r?\n(.*?)\r?\n?[ \t]*```", re.DOTALL)


class AnswerRejected(Exception):
    """An answer that must not be used; ``reason`` is one of :data:`REASONS`."""

    def __init__(self, reason: str, detail: str) -> None:
        if reason not in REASONS:
            raise ValueError(f"unknown rejection reason {reason!r}")
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


class RejectionCounter:
    """Thread-safe counts of rejections by reason (the worker records from its threads)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: Counter[str] = Counter()
        self.accepted = 0

    def reject(self, reason: str) -> None:
        with self._lock:
            self._counts[reason] += 1

    def accept(self) -> None:
        with self._lock:
            self.accepted += 1

    @property
    def counts(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)

    @property
    def rejected(self) -> int:
        with self._lock:
            return sum(self._counts.values())


class GridLike(Protocol):
    """What parsing needs from an interaction space: its shape and per-cell safety."""

    @property
    def n_cols(self) -> int: ...

    @property
    def n_rows(self) -> int: ...

    def cell(self, row: int, col: int) -> Cell: ...

    def is_safe(self, row: int, col: int) -> bool: ...


@dataclass(frozen=True)
class ParsedGroup:
    group: Group
    reasoning: str


@dataclass(frozen=True)
class ParsedCell:
    cell: Cell
    reasoning: str


MAX_ANSWER_CHARS = 20_000  # far beyond any honest answer; bounds the parser's work on garbage


class _DuplicateKey(Exception):
    def __init__(self, key: str) -> None:
        super().__init__(key)
        self.key = key


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """``json.loads``' object hook: Python keeps the last of two equal keys silently; we refuse them."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


def _loads(text: str) -> Any:
    return json.loads(text, object_pairs_hook=_unique_keys)


def extract_json(text: str | None) -> dict[str, Any]:
    """The JSON object in ``text``: the whole text, or the one fenced block it contains.

    Prose around a fenced block is allowed (models like to explain); prose around bare
    JSON is not, and two fenced blocks are ambiguous, so both are rejected.
    """
    if text is None or not text.strip():
        raise AnswerRejected("empty", "the answer has no text")
    if len(text) > 4 * MAX_ANSWER_CHARS:  # not even worth stripping
        raise AnswerRejected("too_long", f"{len(text)} characters > {MAX_ANSWER_CHARS}")
    body = text.strip()
    if len(body) > MAX_ANSWER_CHARS:
        raise AnswerRejected("too_long", f"{len(body)} characters > {MAX_ANSWER_CHARS}")
    try:
        data = _loads(body)
    except _DuplicateKey as exc:
        raise AnswerRejected("duplicate_key", f"key {_snippet(exc.key, 40)} appears twice in one object") from None
    except json.JSONDecodeError:
        blocks = _FENCE.findall(body)
        if len(blocks) != 1:
            what = "no JSON object and no fenced block" if not blocks else f"{len(blocks)} fenced blocks"
            raise AnswerRejected("not_json", f"{what} in {_snippet(body)}") from None
        try:
            data = _loads(blocks[0])
        except _DuplicateKey as exc:
            raise AnswerRejected("duplicate_key", f"key {_snippet(exc.key, 40)} appears twice in one object") from None
        except json.JSONDecodeError as exc:
            raise AnswerRejected("not_json", f"fenced block is not JSON ({exc.msg}) in {_snippet(body)}") from None
        except (RecursionError, ValueError) as exc:  # absurd nesting, integers over Python's digit limit
            raise AnswerRejected("not_json", f"fenced block cannot be parsed ({type(exc).__name__})") from None
    except (RecursionError, ValueError) as exc:
        raise AnswerRejected("not_json", f"cannot be parsed ({type(exc).__name__}) in {_snippet(body)}") from None
    if not isinstance(data, dict):
        raise AnswerRejected("not_object", f"expected a JSON object, got {type(data).__name__}")
    return data


def _snippet(text: str, n: int = 80) -> str:
    one = " ".join(text.split())
    return repr(one if len(one) <= n else one[: n - 3] + "...")


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _check_fields(data: dict[str, Any], required: tuple[str, ...]) -> str:
    missing = [k for k in required if k not in data]
    if missing:
        raise AnswerRejected("missing_field", f"missing {missing}; got keys {sorted(data)}")
    unknown = [k for k in data if k not in required]
    if unknown:
        raise AnswerRejected("unknown_field", f"unexpected keys {sorted(unknown)}")
    reasoning = data["reasoning"]
    if not isinstance(reasoning, str):
        raise AnswerRejected("bad_type", f"'reasoning' must be a string, got {type(reasoning).__name__}")
    return reasoning


def parse_group(text: str | None, live_ids: Iterable[int], t: float) -> ParsedGroup:
    """A companion group from ``{"reasoning": str, "members": [int, ...]}``.

    Every member must be a live track: a model that names a person who is not in the
    scene has misread the picture, and its other IDs are not trusted either.
    """
    data = extract_json(text)
    reasoning = _check_fields(data, ("reasoning", "members"))
    members = data["members"]
    if not isinstance(members, list) or not all(_is_int(m) for m in members):
        raise AnswerRejected("bad_type", f"'members' must be a list of integers, got {members!r}")
    if not members:
        raise AnswerRejected("empty_group", "'members' is empty")
    if len(set(members)) != len(members):
        raise AnswerRejected("duplicate_id", f"'members' repeats an ID: {members}")
    live = frozenset(int(i) for i in live_ids)
    unknown = sorted(set(members) - live)
    if unknown:
        raise AnswerRejected("unknown_id", f"IDs {unknown} are not live tracks (live: {sorted(live)})")
    return ParsedGroup(group=Group(members=frozenset(members), t=t), reasoning=reasoning)


def parse_cell(text: str | None, space: GridLike) -> ParsedCell:
    """A cell from ``{"reasoning": str, "row": int, "col": int}``, in the grid and safe."""
    data = extract_json(text)
    reasoning = _check_fields(data, ("reasoning", "row", "col"))
    row, col = data["row"], data["col"]
    if not _is_int(row) or not _is_int(col):
        raise AnswerRejected("bad_type", f"'row' and 'col' must be integers, got {row!r}, {col!r}")
    return ParsedCell(cell=check_cell(row, col, space), reasoning=reasoning)


def check_cell(row: int, col: int, space: GridLike) -> Cell:
    """The live cell at (row, col) if it lies in the grid and is safe; else AnswerRejected.

    Used at parse time and again when an answer is used on a later tick, because the
    space moves with the group and a cell that was safe may not be any more.
    """
    m, n = space.n_rows, space.n_cols
    if not (1 <= row <= m and 1 <= col <= n):
        raise AnswerRejected("out_of_grid", f"cell (row {row}, col {col}) is outside the {m} x {n} grid")
    if not space.is_safe(row, col):
        raise AnswerRejected("unsafe_cell", f"cell (row {row}, col {col}) is unsafe")
    return space.cell(row, col)
