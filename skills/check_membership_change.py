"""CheckMembershipChange: notice a member leaving or a newcomer joining, and say so."""

from __future__ import annotations

import logging
from typing import Any

import py_trees
from py_trees.ports import PortInformation

from bt_companion.decisions import DecisionLog, NullDecisionLog, log_of
from bt_companion.model import Group, MembershipChange
from bt_companion.reasoning.membership import MembershipConfig, MembershipMonitor
from bt_companion.tree.context import Context
from bt_companion.tree.skill import Skill, config_from, params_from

Status = py_trees.common.Status
log = logging.getLogger(__name__)


class CheckMembershipChange(Skill):
    """Emit left/joined events (IDs, time) when the group changes, and ask for a new group and cell.

    A change must persist for ``confirm_s`` before it is reported, so one odd answer (a
    fallback that briefly disagrees with the VLM) is not a member leaving. The event's time
    is when the change was first seen, not when it was confirmed. Each confirmed change
    bumps ``requery``: IdentifyGroup asks its reasoner again at once and SelectCell asks for
    a new cell for the new formation. Always SUCCESS (a condition-free observer); FAILURE
    only before any group exists. The rules are ``reasoning.membership.MembershipMonitor``.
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
    PARAMETERS = params_from(MembershipConfig)

    def __init__(self, name: str | None = None, **params: Any) -> None:
        super().__init__(name=name, **params)
        self._monitor = MembershipMonitor(config_from(MembershipConfig, self.params))
        self._decisions: DecisionLog = NullDecisionLog()

    def on_setup(self, context: Context) -> None:
        self._decisions = log_of(context.services)

    def update(self) -> Status:
        group = self.read_input("group")
        if group is None:
            self.feedback_message = "no group yet"
            return Status.FAILURE
        monitor = self._monitor
        now = self.clock.now()
        for change in monitor.update(frozenset(group.members), now):
            self._set_output("change", change)
            log.info("membership change at %.2f s: %s %s", change.t, change.kind, sorted(change.ids))
            self._decisions.record(now, "membership", change=change.kind, ids=change.ids, seen_t=change.t)
        self._set_output("events", tuple(monitor.events))
        self._set_output("requery", monitor.requery)
        if monitor.events:
            last = monitor.events[-1]
            self.feedback_message = f"last change: {last.kind} {sorted(last.ids)} at {last.t:.1f} s"
        else:
            self.feedback_message = f"group {sorted(group.members)}"
        return Status.SUCCESS


__all__ = ["CheckMembershipChange"]
