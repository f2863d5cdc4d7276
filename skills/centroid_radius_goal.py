"""CentroidRadiusGoal: walk on a circle around the group's centroid (the ablation without the interaction space)."""

from __future__ import annotations

from typing import Any

import numpy as np
import py_trees
from py_trees.ports import PortInformation

from bt_companion.model import Goal, Group, RobotState, Scene
from bt_companion.reasoning.centroid_goal import SOURCE, CentroidGoalConfig, centroid_radius_goal
from bt_companion.tree.skill import Skill, config_from, params_from

Status = py_trees.common.Status


class CentroidRadiusGoal(Skill):
    """The goal ``gap_m`` past the farthest member from the centroid, on the side the robot is on.

    In place of BuildInteractionSpace and the cell choice (``trees/companion_no_space.yaml``):
    no grid, no unsafe cells, no reasoner; the nearest point of that circle to the robot,
    facing the group's walk (``reasoning.centroid_goal``). Fails when no member is tracked.
    """

    INPUT_PORTS = {
        "group": PortInformation(data_type=Group, required=True, description="the companion group"),
        "tracks": PortInformation(data_type=tuple, required=True, description="tracked people (model.Track)"),
        "robot": PortInformation(data_type=RobotState, required=True, description="robot state in odom"),
    }
    OUTPUT_PORTS = {
        "goal": PortInformation(data_type=Goal, required=True, description="where to walk (odom)"),
        "source": PortInformation(data_type=str, required=False, description=f"'{SOURCE}'"),
    }
    PARAMETERS = params_from(CentroidGoalConfig)

    def __init__(self, name: str | None = None, **params: Any) -> None:
        super().__init__(name=name, **params)
        self._config = config_from(CentroidGoalConfig, self.params)  # a bad value fails at load time

    def update(self) -> Status:
        group = self.read_input("group")
        tracks = self.read_input("tracks")
        robot = self.read_input("robot")
        if group is None or tracks is None or robot is None:
            self.feedback_message = "no group, tracks or robot yet"
            return Status.FAILURE
        scene = Scene(t=robot.t, robot=robot, tracks=tuple(tracks), obstacles=np.zeros((0, 2)))
        try:
            goal = centroid_radius_goal(scene, frozenset(group.members), self._config)
        except ValueError as exc:
            self.feedback_message = str(exc)
            return Status.FAILURE
        goal = Goal(x=goal.x, y=goal.y, yaw=goal.yaw, t=self.clock.now(), source=SOURCE, vx=goal.vx, vy=goal.vy)
        self._set_output("goal", goal)
        self._set_output("source", SOURCE)
        self.feedback_message = f"goal ({goal.x:.2f}, {goal.y:.2f}) around the centroid"
        return Status.SUCCESS


__all__ = ["CentroidRadiusGoal"]
