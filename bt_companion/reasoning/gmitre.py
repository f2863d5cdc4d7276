"""Group-detection scores: G-MITRE (Solera et al., TPAMI 2016) and exact-group F1.

MITRE (Vilain et al., MUC-6 1995) scores a partition by links: a key group ``S`` needs
``|S| - 1`` links, and a response that splits it into ``|p(S)|`` parts misses
``|p(S)| - 1`` of them, so recall = sum(|S| - |p(S)|) / sum(|S| - 1) and precision is the
same with key and response swapped. Plain MITRE gives singletons no weight (they need no
links), so a detector that calls everyone a singleton is never rewarded for the walkers it
gets right. Solera et al.'s G-MITRE fixes that by giving every person a fake counterpart:
a singleton ``{i}`` becomes the pair ``{i, i'}``, and a member of a real group gets ``{i'}``
as a singleton of its own. Both partitions then cover the same elements, a correctly
predicted singleton earns one link, and a wrong merge of a walker into a group breaks it.

Scores over many windows are accumulated micro-style (numerators and denominators summed,
as MITRE does over the documents of a corpus), so a crowded window weighs more than an
empty one; :class:`GroupScore` keeps the raw sums for that.

Exact-group F1 counts a predicted group of two or more as a hit only if the same set of
people is a true group (singletons are excluded, since they would dominate the count).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

Partition = Sequence[Iterable[int]]


@dataclass(frozen=True)
class LinkCounts:
    """MITRE's sums for one direction: ``correct`` = sum(|S|-|p(S)|), ``needed`` = sum(|S|-1)."""

    correct: int
    needed: int


def _normalise(partition: Partition) -> list[frozenset[int]]:
    groups = [frozenset(int(i) for i in g) for g in partition]
    groups = [g for g in groups if g]
    seen: set[int] = set()
    for g in groups:
        if seen & g:
            raise ValueError(f"not a partition: {sorted(seen & g)} in more than one group")
        seen |= g
    return groups


def mitre_links(key: Partition, response: Partition) -> LinkCounts:
    """MITRE link counts of ``response`` against ``key`` (recall direction).

    An element of a key group that the response does not contain counts as its own part,
    which is Vilain et al.'s convention.
    """
    return _mitre_any(_normalise(key), _normalise(response))


def with_counterparts(partition: Partition) -> list[frozenset[tuple[int, bool]]]:
    """Solera et al.'s augmentation: each person ``i`` gets a fake counterpart ``(i, True)``.

    A singleton ``{i}`` becomes ``{i, i'}``; each member of a group of two or more keeps its
    group and its counterpart is a singleton ``{i'}``.
    """
    out: list[frozenset[tuple[int, bool]]] = []
    for g in _normalise(partition):
        if len(g) == 1:
            (i,) = tuple(g)
            out.append(frozenset({(i, False), (i, True)}))
        else:
            out.append(frozenset((i, False) for i in g))
            out.extend(frozenset({(i, True)}) for i in g)
    return out


def _mitre_any(key: list[frozenset], response: list[frozenset]) -> LinkCounts:
    label: dict[object, int] = {}
    for k, g in enumerate(response):
        for i in g:
            label[i] = k
    correct = needed = 0
    for s in key:
        parts = {label.get(i, ("missing", i)) for i in s}
        correct += len(s) - len(parts)
        needed += len(s) - 1
    return LinkCounts(correct, needed)


@dataclass(frozen=True)
class GroupScore:
    """Accumulated sums for G-MITRE and exact-group matching over one or more windows."""

    recall_correct: int = 0
    recall_needed: int = 0
    precision_correct: int = 0
    precision_needed: int = 0
    exact_hits: int = 0
    predicted_groups: int = 0
    true_groups: int = 0
    windows: int = 0

    def __add__(self, other: GroupScore) -> GroupScore:
        return GroupScore(*(a + b for a, b in zip(_fields(self), _fields(other), strict=True)))

    @property
    def recall(self) -> float:
        return _ratio(self.recall_correct, self.recall_needed)

    @property
    def precision(self) -> float:
        return _ratio(self.precision_correct, self.precision_needed)

    @property
    def f1(self) -> float:
        return _f1(self.precision, self.recall)

    @property
    def exact_precision(self) -> float:
        return _ratio(self.exact_hits, self.predicted_groups)

    @property
    def exact_recall(self) -> float:
        return _ratio(self.exact_hits, self.true_groups)

    @property
    def exact_f1(self) -> float:
        return _f1(self.exact_precision, self.exact_recall)

    def as_dict(self) -> dict[str, float | int]:
        return {
            "precision": self.precision,
            "recall": self.recall,
            "f1": self.f1,
            "exact_precision": self.exact_precision,
            "exact_recall": self.exact_recall,
            "exact_f1": self.exact_f1,
            "windows": self.windows,
            "true_groups": self.true_groups,
            "predicted_groups": self.predicted_groups,
        }


def _fields(s: GroupScore) -> tuple[int, ...]:
    return (
        s.recall_correct,
        s.recall_needed,
        s.precision_correct,
        s.precision_needed,
        s.exact_hits,
        s.predicted_groups,
        s.true_groups,
        s.windows,
    )


def _ratio(num: int, den: int) -> float:
    # An empty denominator means there was nothing to get wrong in that direction.
    return 1.0 if den == 0 else num / den


def _f1(p: float, r: float) -> float:
    return 0.0 if p + r == 0 else 2 * p * r / (p + r)


def score_window(truth: Partition, predicted: Partition) -> GroupScore:
    """G-MITRE and exact-group sums for one window; both partitions must cover the same people."""
    t = _normalise(truth)
    p = _normalise(predicted)
    t_people = set().union(*t) if t else set()
    p_people = set().union(*p) if p else set()
    if t_people != p_people:
        diff = sorted(t_people ^ p_people)
        raise ValueError(f"truth and prediction cover different people: {diff}")
    ta, pa = with_counterparts(t), with_counterparts(p)
    rec = _mitre_any(ta, pa)
    prec = _mitre_any(pa, ta)
    true_multi = {g for g in t if len(g) >= 2}
    pred_multi = {g for g in p if len(g) >= 2}
    return GroupScore(
        recall_correct=rec.correct,
        recall_needed=rec.needed,
        precision_correct=prec.correct,
        precision_needed=prec.needed,
        exact_hits=len(true_multi & pred_multi),
        predicted_groups=len(pred_multi),
        true_groups=len(true_multi),
        windows=1,
    )


def gmitre(truth: Partition, predicted: Partition) -> tuple[float, float, float]:
    """(precision, recall, F1) of G-MITRE for one pair of partitions."""
    s = score_window(truth, predicted)
    return s.precision, s.recall, s.f1
