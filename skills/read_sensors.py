"""ReadSensors: the tree's one read of the robot each tick."""

from __future__ import annotations

import py_trees
from py_trees.ports import PortInformation

from bt_companion.io import SensorFrame
from bt_companion.model import RobotState
from bt_companion.tree.context import Context
from bt_companion.tree.skill import Skill


class ReadSensors(Skill):
    """Read the newest sensor frame from the robot and publish it with the robot state.

    Reading once per tick in one place means every skill downstream sees the same frame,
    and the staleness checks (FreshData) have one time stamp to look at.
    """

    INPUT_PORTS: dict[str, PortInformation] = {}
    OUTPUT_PORTS = {
        "frame": PortInformation(data_type=SensorFrame, required=True, description="newest sensor frame"),
        "robot": PortInformation(data_type=RobotState, required=True, description="robot state in odom"),
    }
    PARAMETERS = {}

    def on_setup(self, context: Context) -> None:
        if context.io is None:
            raise RuntimeError(f"{self.name}: the run context has no robot io")
        self._io = context.io

    def update(self) -> py_trees.common.Status:
        frame = self._io.read()
        self._set_output("frame", frame)
        self._set_output("robot", frame.robot)
        return py_trees.common.Status.SUCCESS
