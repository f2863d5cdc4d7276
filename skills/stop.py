"""Stop: command zero velocity."""

from __future__ import annotations

import py_trees
from py_trees.ports import PortInformation

from bt_companion.decisions import log_of
from bt_companion.model import VelocityCommand
from bt_companion.tree.context import Context
from bt_companion.tree.skill import Param, Skill


class Stop(Skill):
    """Send a zero-velocity command; the safe last resort of every fallback chain.

    It succeeds (or keeps RUNNING when ``hold`` is set) so that a Selector ending in Stop
    always leaves the robot standing still rather than coasting on a stale command.
    """

    INPUT_PORTS: dict[str, PortInformation] = {}
    OUTPUT_PORTS = {
        "command": PortInformation(data_type=VelocityCommand, required=False, description="the command sent"),
    }
    PARAMETERS = {
        "hold": Param(bool, default=False, description="return RUNNING instead of SUCCESS (stay stopped)"),
        "reason": Param(str, default="", description="why the robot stops; logged and shown as feedback"),
    }

    def on_setup(self, context: Context) -> None:
        if context.io is None:
            raise RuntimeError(f"{self.name}: the run context has no robot io")
        self._io = context.io
        self._decisions = log_of(context.services)

    def update(self) -> py_trees.common.Status:
        if self.status == py_trees.common.Status.INVALID:  # a new activation, not the same stop going on
            self._decisions.record(self.clock.now(), "stop", skill=self.name, reason=self.params.reason)
        command = VelocityCommand.zero()
        self._io.command(command)
        self._set_output("command", command)
        self.feedback_message = f"stopped{': ' + self.params.reason if self.params.reason else ''}"
        return py_trees.common.Status.RUNNING if self.params.hold else py_trees.common.Status.SUCCESS
