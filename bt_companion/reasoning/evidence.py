"""Trajectory evidence against a reasoner's group answer: who walks with whom, seen in the tracks.

A VLM can return a perfectly well-formed answer that is wrong: it names a passer-by, or drops
a member who is still walking in step with the others. Parsing cannot catch that; the tracks
can. Before a group answer steers the robot it is settled against this evidence:

* two people *walk together* when they are within ``together_m`` and either both stand or
  their velocities differ by at most ``speed_diff_mps``;
* a named person who is linked (through a chain of walking-together pairs among the named
  and the previous members) to no previous member is a disagreement and is left out: the
  answer named someone the group is not walking with;
* a previous member the answer dropped who still walks together with at least half of the
  remaining named members is a disagreement and is kept: nothing in the tracks says they left.

With no previous group there is nothing to hold the answer against, and it is used as given.
Disagreements are reported, so the fallback's evidence is visible, never silently followed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bt_companion.model import STANDING_SPEED_MPS, Group, Scene, Track
from bt_companion.settings import check_settings, setting


@dataclass(frozen=True)
class EvidenceConfig:
    """When the tracks say two people walk together."""

    together_m: float = setting(2.5, "people closer than this may walk together", above=0.0)
    speed_diff_mps: float = setting(0.6, "walking together: velocities differ by at most this", above=0.0)

    def __post_init__(self) -> None:
        check_settings(self)


@dataclass(frozen=True)
class Settled:
    """A group answer after the evidence: the members to use and the disagreements found."""

    members: frozenset[int]
    left_out: frozenset[int]  # named, but walking with none of the group
    kept: frozenset[int]  # dropped, but still walking in step

    @property
    def disagrees(self) -> bool:
        return bool(self.left_out or self.kept)

    def describe(self) -> str:
        parts = []
        if self.left_out:
            parts.append(f"left out {sorted(self.left_out)} (walk with none of the group)")
        if self.kept:
            parts.append(f"kept {sorted(self.kept)} (still walk in step)")
        return "; ".join(parts)


def walk_together(a: Track, b: Track, config: EvidenceConfig) -> bool:
    """Close, and standing together or moving alike."""
    if float(np.hypot(a.x - b.x, a.y - b.y)) > config.together_m:
        return False
    if a.speed <= STANDING_SPEED_MPS and b.speed <= STANDING_SPEED_MPS:
        return True
    return float(np.hypot(a.vx - b.vx, a.vy - b.vy)) <= config.speed_diff_mps


def settle_group_answer(scene: Scene, named: frozenset[int], previous: Group | None,
                        config: EvidenceConfig) -> Settled:
    """The members of an answer naming ``named`` (live IDs), held against the previous group."""
    by_id = {tr.id: tr for tr in scene.tracks}
    prev = frozenset(previous.members & by_id.keys()) if previous is not None else frozenset()
    if not prev or not named:
        return Settled(members=named, left_out=frozenset(), kept=frozenset())
    # who is linked to a previous member through walking-together pairs among named + previous
    pool = sorted(named | prev)
    linked = set(prev)
    frontier = list(prev)
    while frontier:
        a = by_id[frontier.pop()]
        for pid in pool:
            if pid not in linked and walk_together(a, by_id[pid], config):
                linked.add(pid)
                frontier.append(pid)
    left_out = frozenset(pid for pid in named if pid not in linked)
    kept_named = named - left_out
    kept: set[int] = set()
    if kept_named:
        for pid in prev - named:
            together = sum(walk_together(by_id[pid], by_id[q], config) for q in kept_named)
            if 2 * together >= len(kept_named):
                kept.add(pid)
    members = frozenset(kept_named | kept)
    if not members:  # the evidence rejects the whole answer: keep the answer's view out of it
        return Settled(members=frozenset(), left_out=left_out, kept=frozenset())
    return Settled(members=members, left_out=left_out, kept=frozenset(kept))


__all__ = ["EvidenceConfig", "Settled", "settle_group_answer", "walk_together"]
