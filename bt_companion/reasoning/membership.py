"""Membership changes: a member leaving or a newcomer joining, confirmed before it is reported.

The believed group flickers when a fallback briefly disagrees with the VLM or a track drops
out for a scan; a change must persist for ``confirm_s`` before it counts. The event's time
is when the change was first seen (what the metrics' ``membership_change_delay_s`` measures
against), not when it was confirmed. Each confirmed change bumps ``requery``, the counter the
reasoner questions watch to ask again at once.
"""

from __future__ import annotations

from dataclasses import dataclass

from bt_companion.model import MembershipChange
from bt_companion.reasoning.asking import PERIOD_EPS_S
from bt_companion.settings import check_settings, setting


@dataclass(frozen=True)
class MembershipConfig:
    confirm_s: float = setting(0.5, "a change must persist this long before it is reported", minimum=0.0)

    def __post_init__(self) -> None:
        check_settings(self)


class MembershipMonitor:
    """Confirmed left/joined events from the stream of believed groups."""

    def __init__(self, config: MembershipConfig) -> None:
        self.config = config
        self.confirmed: frozenset[int] | None = None
        self.events: list[MembershipChange] = []
        self.requery = 0
        self._candidate: frozenset[int] | None = None
        self._candidate_t = 0.0

    def update(self, members: frozenset[int], now: float) -> tuple[MembershipChange, ...]:
        """Feed the group believed now; returns the changes confirmed by this call (often none)."""
        if self.confirmed is None:
            self.confirmed = members
            return ()
        if members == self.confirmed:
            self._candidate = None
            return ()
        if members != self._candidate:
            self._candidate, self._candidate_t = members, now
        if now - self._candidate_t < self.config.confirm_s - PERIOD_EPS_S:
            return ()
        new = tuple(
            MembershipChange(kind=kind, ids=frozenset(ids), t=self._candidate_t)
            for kind, ids in (("left", self.confirmed - members), ("joined", members - self.confirmed))
            if ids
        )
        self.events.extend(new)
        self.confirmed = members
        self._candidate = None
        self.requery += 1
        return new


__all__ = ["MembershipConfig", "MembershipMonitor"]
