"""Skills used only by the simulator tests: drive at a fixed velocity, and believe a fixed group."""

from __future__ import annotations

import math

from py_trees.common import Status
from py_trees.ports import PortInformation

from bt_companion.model import Group, VelocityCommand
from bt_companion.tree.registry import SkillRegistry
from bt_companion.tree.skill import Param, Skill


class Drive(Skill):
    """Command a fixed body velocity until ``until_s`` (sim time), then fail (so a Selector stops)."""

    INPUT_PORTS: dict[str, PortInformation] = {}
    OUTPUT_PORTS: dict[str, PortInformation] = {}
    PARAMETERS = {
        "vx": Param(float, default=0.0, description="m/s forward"),
        "vy": Param(float, default=0.0, description="m/s left"),
        "wz": Param(float, default=0.0, description="rad/s"),
        "until_s": Param(float, default=math.inf, description="stop driving at this sim time"),
    }

    def on_setup(self, context) -> None:
        self._io = context.io

    def update(self) -> Status:
        if self.clock.now() >= self.params.until_s:
            return Status.FAILURE
        self._io.command(VelocityCommand(self.params.vx, self.params.vy, self.params.wz))
        return Status.RUNNING


class BelieveGroup(Skill):
    """Write a fixed believed companion group to ``group`` (from ``from_s`` on)."""

    INPUT_PORTS: dict[str, PortInformation] = {}
    OUTPUT_PORTS = {"group": PortInformation(data_type=Group, required=True, description="believed group")}
    PARAMETERS = {
        "members": Param(list, description="track ids"),
        "from_s": Param(float, default=0.0, description="start believing at this sim time"),
    }

    def update(self) -> Status:
        if self.clock.now() >= self.params.from_s:
            self._set_output("group", Group(frozenset(self.params.members), self.clock.now()))
        return Status.SUCCESS


def sim_registry() -> SkillRegistry:
    """The installed skills plus Drive and BelieveGroup."""
    registry = SkillRegistry.from_entry_points()
    extra = SkillRegistry.from_classes({"Drive": Drive, "BelieveGroup": BelieveGroup})
    registry.extend(extra)
    return registry
