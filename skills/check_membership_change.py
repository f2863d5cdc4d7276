"""CheckMembershipChange: notice a member leaving or a newcomer joining, and say so."""

from __future__ import annotations

import logging
from typing import Any

import py_trees
from py_trees.ports import PortInformation

from bt_companion.model import Group, MembershipChange
from bt_companion.tree.skill import Param, Skill

Status = py_trees.common.Status
log = logging.getLogger(__name__)


class CheckMembershipChange(Skill):
    """Emit left/joined events (IDs, time) when the group changes, and ask for a new group and cell.

    A change must persist for ``confirm_s`` before it is reported, so one odd answer (a
    fallback that briefly disagrees with the VLM) is not a member leaving. The event's time
    is when the change was first seen, not when it was confirmed. Each confirmed change
    bumps ``requery``: IdentifyGroup asks its reasoner again at once and SelectCell asks for
    a new cell for the new formation. Always SUCCESS (a condition-free observer); FAILURE
    only before any group exists.
    """

    INPUT_PORTS = {
        "group": PortInformation(data_type=Group, required=True, description="the believed companion group"),
    }
    OUTPUT_PORTS = {
        "change": PortInformation(data_type=MembershipChange, required=False,
                                  description="the latest change (left or joined)"),
        "events": PortInformation(data_type=tuple, required=False,
                                  description="every change so far (model.MembershipChange), oldest first"),
        "requery": PortInformation(data_type=int, required=False,
                                   description="bumped on every confirmed change"),
    }
    PARAMETERS = {
        "confirm_s": Param(float, default=0.5, minimum=0.0,
                           description="a change must persist this long before it is reported"),
    }

    def __init__(self, name: str | None = None, **params: Any) -> None:
        super().__init__(name=name, **params)
        self._confirmed: frozenset[int] | None = None
        self._candidate: frozenset[int] | None = None
        self._candidate_t = 0.0
        self._events: list[MembershipChange] = []
        self._requery = 0

    def update(self) -> Status:
        group = self.read_input("group")
        if group is None:
            self.feedback_message = "no group yet"
            return Status.FAILURE
        now = self.clock.now()
        members = frozenset(group.members)
        if self._confirmed is None:
            self._confirmed = members
            self._set_output("events", ())
            self._set_output("requery", self._requery)
            self.feedback_message = f"group {sorted(members)}"
            return Status.SUCCESS
        if members == self._confirmed:
            self._candidate = None
        else:
            if members != self._candidate:
                self._candidate, self._candidate_t = members, now
            if now - self._candidate_t >= self.params.confirm_s - 1e-9:
                self._confirm(members, self._candidate_t)
        self._set_output("events", tuple(self._events))
        self._set_output("requery", self._requery)
        if self._events:
            last = self._events[-1]
            self.feedback_message = f"last change: {last.kind} {sorted(last.ids)} at {last.t:.1f} s"
        return Status.SUCCESS

    def _confirm(self, members: frozenset[int], t: float) -> None:
        assert self._confirmed is not None
        left = self._confirmed - members
        joined = members - self._confirmed
        for kind, ids in (("left", left), ("joined", joined)):
            if ids:
                change = MembershipChange(kind=kind, ids=frozenset(ids), t=t)
                self._events.append(change)
                self._set_output("change", change)
                log.info("membership change at %.2f s: %s %s", t, kind, sorted(ids))
        self._confirmed = members
        self._candidate = None
        self._requery += 1


__all__ = ["CheckMembershipChange"]
