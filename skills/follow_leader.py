"""FollowLeader: People as Planner's leader choice and sub-goal (the ``pp`` baseline).

A thin adapter over ``control.people_as_planner.PeopleAsPlanner``; the module docstring there
cites the source (Liao et al., github.com/centiLinda/PeopleAsPlanner) and says where we depart
from it.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import py_trees
from py_trees.ports import PortInformation

from bt_companion.control.people_as_planner import (
    PeopleAsPlanner,
    PeopleAsPlannerConfig,
    StartingHeading,
    social_force_command,
)
from bt_companion.model import Goal, Group, RobotState, VelocityCommand
from bt_companion.tree.context import Context
from bt_companion.tree.skill import Skill, config_from, params_from

Status = py_trees.common.Status
log = logging.getLogger(__name__)  # stderr through logging: stdout stays the commands' output


class FollowLeader(Skill):
    """Sub-goal behind the pedestrian who best leads toward the robot's goal (People as Planner).

    Each tick every person in view is scored (goal heading, speed, position ahead; a bonus for
    the current leader), the best becomes the leader, and the sub-goal is the clearest point
    just behind them on the robot's side. The robot's goal is fixed once, from the companion
    ``group``: ahead of its centre, the way it walked over its first ``heading_travel_m``
    (the group is read for nothing else). With no leader the sub-goal lies toward the goal
    (``no_leader: goal``, the source's) or where the robot stands (``no_leader: stay``).
    SUCCESS with a goal every tick after that; FAILURE (the Stop sibling) until then.

    ``controller: social_force`` (the source's) drives the robot itself with the source's
    social-force law at its speeds (the leader's, 2 m/s to catch up, 1.4 m/s alone): put no
    controller after it. ``controller: mppi`` only writes the goal, for a TrackWithMPPICBF.
    """

    INPUT_PORTS = {
        "group": PortInformation(data_type=Group, required=False,
                                 description="the companion group, used only to fix the robot's goal"),
        "tracks": PortInformation(data_type=tuple, required=True, description="tracked people (model.Track)"),
        "robot": PortInformation(data_type=RobotState, required=True, description="robot state in odom"),
        "obstacles": PortInformation(data_type=np.ndarray, required=False,
                                     description="(K, 2) obstacle points in odom (they block lines of sight)"),
    }
    OUTPUT_PORTS = {
        "goal": PortInformation(data_type=Goal, required=True, description="the sub-goal for the controller"),
        "leader": PortInformation(data_type=int, required=False,
                                  description="the leader's track ID (-1: none, heading for the goal)"),
        "members": PortInformation(data_type=Group, required=False,
                                   description="whom the robot accompanies: the leader alone, while there is one "
                                               "(the metrics' belief)"),
        "route_goal": PortInformation(data_type=Goal, required=False,
                                      description="the robot's own goal (fixed once the group is known)"),
        "command": PortInformation(data_type=VelocityCommand, required=False,
                                   description="the command sent (controller: social_force)"),
    }
    PARAMETERS = params_from(PeopleAsPlannerConfig)

    def __init__(self, name: str | None = None, **params: Any) -> None:
        super().__init__(name=name, **params)
        self._config: PeopleAsPlannerConfig = config_from(PeopleAsPlannerConfig, self.params)
        self._planner = PeopleAsPlanner(self._config)
        self._heading = StartingHeading(self._config)
        self._io: Any = None

    @property
    def planner(self) -> PeopleAsPlanner:
        return self._planner

    def on_setup(self, context: Context) -> None:
        if self._config.controller == "social_force" and context.io is None:
            raise RuntimeError(f"{self.name}: controller social_force needs the run context's robot io")
        self._io = context.io
        self._planner = PeopleAsPlanner(self._config)  # a new run: no history, no leader, no goal
        self._heading = StartingHeading(self._config)

    def update(self) -> Status:
        robot = self.read_input("robot")
        if not isinstance(robot, RobotState):
            self.feedback_message = "no robot state"
            self._drive(VelocityCommand.zero())
            return Status.FAILURE
        tracks = self.read_input("tracks")
        tracks = tuple(tracks) if isinstance(tracks, (tuple, list)) else ()
        planner = self._planner
        planner.observe(robot.position, tracks)
        now = self.clock.now()
        if planner.goal is None:
            group = self.read_input("group")
            if not isinstance(group, Group):
                self.feedback_message = "no group yet"
                self._drive(VelocityCommand.zero())
                return Status.FAILURE
            goal = self._heading.update(tuple(tr for tr in tracks if tr.id in group.members))
            if goal is None:
                self.feedback_message = "waiting for the group to walk"
                self._drive(VelocityCommand.zero())
                return Status.FAILURE
            planner.goal = goal
            log.info(f"{self.name}: the robot's goal is ({goal[0]:.1f}, {goal[1]:.1f})")
            self._set_output("route_goal", Goal(x=float(goal[0]), y=float(goal[1]), t=now, source="pp_route"))
        obstacles = self.read_input("obstacles")
        points = obstacles if isinstance(obstacles, np.ndarray) else None
        step = planner.plan(robot.position, tracks, points)
        if self._config.controller == "social_force":
            self._drive(social_force_command(robot, step, tracks, points, planner.goal, self._config))
        self._set_output("leader", -1 if step.leader_id is None else int(step.leader_id))
        if step.leader_id is not None:
            self._set_output("members", Group(members=frozenset({int(step.leader_id)}), t=robot.t))
        self._set_output("goal", Goal(x=float(step.subgoal[0]), y=float(step.subgoal[1]), t=now,
                                      source=f"pp_{step.mode}"))
        self.feedback_message = (f"leader {step.leader_id} ({step.scores[step.leader_id].total:.2f})"
                                 if step.leader_id is not None else f"no leader: {step.mode}")
        return Status.SUCCESS

    def _drive(self, command: VelocityCommand) -> None:
        """Send ``command`` when this skill is the controller (social_force); else leave it to the tree."""
        if self._config.controller != "social_force" or self._io is None:
            return
        self._io.command(command)
        self._set_output("command", command)



__all__ = ["FollowLeader"]
