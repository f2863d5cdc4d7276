"""FollowNearest: drive to a point beside the nearest person with plain proportional control.

A deliberately simple baseline. It exercises the simulator end to end (sensors -> tracks ->
command) before the companion exists, and it shows the failure the paper's method fixes: it
follows *a person*, not the group, so it goes wherever the nearest person goes.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from typing import Any

import numpy as np
import py_trees
from py_trees.ports import PortInformation

from bt_companion.control.follow import FollowConfig, follow_command
from bt_companion.control.gate import safety_config
from bt_companion.model import RobotState, VelocityCommand
from bt_companion.tree.context import Context
from bt_companion.tree.skill import Skill, config_from, params_from

Status = py_trees.common.Status
log = logging.getLogger(__name__)


class FollowNearest(Skill):
    """Drive to a point beside the nearest person (proportional control with velocity feed-forward).

    The law is ``control.follow.follow_command``: feed-forward of the person's velocity plus a
    proportional pull to the point beside them, clipped to ``max_speed_mps``; the robot turns
    to face the person's walking direction. FAILURE (and a zero command) when there is
    nobody to follow. ``max_speed_mps`` may tighten the robot's limit (run config ``safety:
    vx_max``), never raise it: at setup it becomes the smaller of the two.
    """

    INPUT_PORTS = {
        "tracks": PortInformation(data_type=tuple, required=True, description="tracked people (model.Track)"),
        "robot": PortInformation(data_type=RobotState, required=True, description="robot state in odom"),
    }
    OUTPUT_PORTS = {
        "command": PortInformation(data_type=VelocityCommand, required=False, description="the command sent"),
    }
    PARAMETERS = params_from(FollowConfig)

    def __init__(self, name: str | None = None, **params: Any) -> None:
        super().__init__(name=name, **params)
        self._tree_config: FollowConfig = config_from(FollowConfig, self.params)
        self._config = self._tree_config

    def on_setup(self, context: Context) -> None:
        if context.io is None:
            raise RuntimeError(f"{self.name}: the run context has no robot io")
        self._io = context.io
        floor = safety_config(context.config).vx_max
        self._config = self._tree_config
        if self._config.max_speed_mps > floor:
            log.warning(f"{self.name}: max_speed_mps={self._config.max_speed_mps:g} is above the robot's limit "
                        f"(run config safety.vx_max); using {floor:g}")
            self._config = replace(self._config, max_speed_mps=floor)

    def update(self) -> Status:
        tracks = self.read_input("tracks") or ()
        robot: RobotState | None = self.read_input("robot")
        if robot is None or not tracks:
            self._send(VelocityCommand.zero())
            self.feedback_message = "nobody to follow" if robot is not None else "no robot state"
            return Status.FAILURE
        rxy = robot.position
        nearest = min(tracks, key=lambda tr: float(np.linalg.norm(tr.position - rxy)))
        self._send(follow_command(robot, nearest, self._config))
        self.feedback_message = f"following {nearest.id}"
        return Status.RUNNING

    def _send(self, cmd: VelocityCommand) -> None:
        self._io.command(cmd)
        self._set_output("command", cmd)
