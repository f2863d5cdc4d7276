"""FollowPerson: the goal at a fixed offset from one target person (the ``mppi_follow`` baseline).

A thin adapter over ``control.person_following.PersonFollower``; the module docstring there
cites the source (Vu & Liu's "MPPI (individual following)" baseline) and says where we
depart from it.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import py_trees
from py_trees.ports import PortInformation

from bt_companion.control.person_following import PersonFollower, PersonFollowingConfig
from bt_companion.model import Goal, Group, RobotState
from bt_companion.tree.context import Context
from bt_companion.tree.skill import Skill, config_from, params_from

Status = py_trees.common.Status
log = logging.getLogger(__name__)  # stderr through logging: stdout stays the commands' output


class FollowPerson(Skill):
    """Goal at a fixed offset from one person: the group member nearest the robot at the start.

    The ``group`` input is read only until the target is chosen (the first tick with a group
    and a member in view); from then on the target is kept whoever comes nearer, and
    everyone else is only an obstacle for the controller. A target whose track ID vanishes
    is predicted at its last velocity for ``coast_s`` and re-acquired by a new track within
    ``reacquire_gate_m`` of the prediction. An offset point next to an obstacle moves to the
    other side, else behind the target. SUCCESS with a goal every tick there is one;
    FAILURE (no goal: the Stop sibling takes over) before a target is chosen and after it
    is lost.
    """

    INPUT_PORTS = {
        "group": PortInformation(data_type=Group, required=False,
                                 description="the companion group, used only to choose the target"),
        "tracks": PortInformation(data_type=tuple, required=True, description="tracked people (model.Track)"),
        "robot": PortInformation(data_type=RobotState, required=True, description="robot state in odom"),
        "obstacles": PortInformation(data_type=np.ndarray, required=False,
                                     description="(K, 2) obstacle points in odom (a blocked side is switched)"),
    }
    OUTPUT_PORTS = {
        "goal": PortInformation(data_type=Goal, required=True, description="the offset point beside the target"),
        "target": PortInformation(data_type=int, required=False, description="the target's track ID"),
        "members": PortInformation(data_type=Group, required=False,
                                   description="whom the robot accompanies: the target alone (the metrics' "
                                               "belief, so a newcomer or leaver is judged as this method "
                                               "treats them)"),
        "status": PortInformation(data_type=str, required=False,
                                  description="following, coasting, reacquired, waiting or lost"),
    }
    PARAMETERS = params_from(PersonFollowingConfig)

    def __init__(self, name: str | None = None, **params: Any) -> None:
        super().__init__(name=name, **params)
        self._follower = PersonFollower(config_from(PersonFollowingConfig, self.params))

    @property
    def follower(self) -> PersonFollower:
        return self._follower

    def on_setup(self, context: Context) -> None:
        self._follower.reset()  # a new run chooses its own target

    def update(self) -> Status:
        robot = self.read_input("robot")
        if not isinstance(robot, RobotState):
            self.feedback_message = "no robot state"
            return Status.FAILURE
        tracks = self.read_input("tracks")
        tracks = tuple(tracks) if isinstance(tracks, (tuple, list)) else ()
        group = self.read_input("group")
        members = group.members if isinstance(group, Group) else None
        before = self._follower.target_id
        obstacles = self.read_input("obstacles")
        step = self._follower.step(self.clock.now(), robot.position, tracks, members,
                                   obstacles if isinstance(obstacles, np.ndarray) else None)
        if step.target_id is not None and step.target_id != before:
            what = "target chosen" if before is None else f"target {before} re-acquired as"
            log.info(f"{self.name}: {what} {step.target_id}")
        self._set_output("status", step.status)
        self.feedback_message = step.message
        if step.goal_xy is None:
            return Status.FAILURE
        self._set_output("target", int(step.target_id) if step.target_id is not None else -1)
        if step.target_id is not None:
            self._set_output("members", Group(members=frozenset({int(step.target_id)}), t=robot.t))
        self._set_output("goal", Goal(x=float(step.goal_xy[0]), y=float(step.goal_xy[1]), yaw=step.yaw,
                                      t=self.clock.now(), source="follow_person",
                                      vx=step.velocity[0], vy=step.velocity[1]))
        return Status.SUCCESS



__all__ = ["FollowPerson"]
