"""SideBySideSFM: the ESFM baseline -- walk beside the group it saw first, driven by social forces.

A thin adapter over ``control.social_force`` (Ferrer, Garrell & Sanfeliu 2013; Repiso et al.
2020): the robot is a social-force particle attracted to a point beside the centroid of the
group and repelled by every person and obstacle. The group is fixed when the skill first sees
one: the first non-empty ``group`` input is latched and later answers are ignored, because
that is how the ESFM accompanies (it has no group re-identification, which is what the paper's
comparison is about).
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from typing import Any

import numpy as np
import py_trees
from py_trees.ports import PortInformation

from bt_companion.control.gate import safety_config
from bt_companion.control.motion import MotionLimits
from bt_companion.control.social_force import (
    SocialForceConfig,
    group_motion,
    side_sign,
    social_force_step,
)
from bt_companion.model import STANDING_SPEED_MPS, Goal, Group, RobotState, Track, VelocityCommand
from bt_companion.tree.context import Context
from bt_companion.tree.skill import Param, Skill, config_from, params_from

Status = py_trees.common.Status
log = logging.getLogger(__name__)


class SideBySideSFM(Skill):
    """Walk beside the first group seen, by social forces (the ESFM baseline); membership fixed at the start.

    The first non-empty ``group`` is latched: its member IDs are the group for the rest of the
    run, whatever ``group`` says later, and the centroid is that of those of them still
    tracked. Each tick the law (``control.social_force.social_force_step``) attracts the robot
    to the point ``side_distance_m`` beside the outermost member, across the group's heading,
    repels it from everyone in ``tracks`` (members, strangers and newcomers alike) and from the
    ``obstacles``, integrates the force over the tick and sends the body-frame command within the
    robot's limits (run config ``safety:``; ``max_speed_mps`` may tighten them, never loosen
    them). Out: the command, the latched group's live members as ``members`` (the belief the
    metrics score), and the side-by-side point as ``goal``. FAILURE with a zero command when
    there is no robot state, no group yet, or none of the latched members is tracked.
    """

    INPUT_PORTS = {
        "group": PortInformation(data_type=Group, required=False,
                                 description="a group answer (IdentifyGroup); only the first non-empty one is used"),
        "tracks": PortInformation(data_type=tuple, required=True, description="tracked people (model.Track)"),
        "robot": PortInformation(data_type=RobotState, required=True, description="robot state in odom"),
        "obstacles": PortInformation(data_type=np.ndarray, required=False,
                                     description="(K, 2) odom obstacle points (DetectPeople)"),
    }
    OUTPUT_PORTS = {
        "command": PortInformation(data_type=VelocityCommand, required=False, description="the command sent"),
        "members": PortInformation(data_type=Group, required=False,
                                   description="the latched members still tracked: the ESFM's belief"),
        "goal": PortInformation(data_type=Goal, required=False, description="the side-by-side point (odom)"),
    }
    PARAMETERS = {
        **params_from(SocialForceConfig),
        "nominal_dt_s": Param(float, default=0.1, above=0.0, maximum=1.0,
                              description="step the force acts over on the first tick (s); later: the tick period"),
        "max_dt_s": Param(float, default=0.5, above=0.0, maximum=2.0,
                          description="longest step a force is integrated over (s), after a pause"),
    }

    def __init__(self, name: str | None = None, **params: Any) -> None:
        super().__init__(name=name, **params)
        self._tree_config: SocialForceConfig = config_from(SocialForceConfig, self.params)
        self._config = self._tree_config
        self._limits = MotionLimits()
        self._members: frozenset[int] | None = None
        self._sign: float | None = None
        self._side_fixed = False
        self._heading: np.ndarray | None = None
        self._last_t: float | None = None

    def on_setup(self, context: Context) -> None:
        if context.io is None:
            raise RuntimeError(f"{self.name}: the run context has no robot io")
        self._io = context.io
        floor = safety_config(context.config)
        self._limits = MotionLimits(vx_max=floor.vx_max, vx_min=floor.vx_min, vy_max=floor.vy_max,
                                    wz_max=floor.wz_max, ax_max=floor.ax_max, ay_max=floor.ay_max,
                                    aw_max=floor.aw_max)
        self._config = self._tree_config
        if self._config.max_speed_mps > floor.vx_max:
            log.warning(f"{self.name}: max_speed_mps={self._config.max_speed_mps:g} is above the robot's limit "
                        f"(run config safety.vx_max); using {floor.vx_max:g}")
            self._config = replace(self._config, max_speed_mps=floor.vx_max)
        self._members = None
        self._sign = None
        self._side_fixed = False
        self._heading = None
        self._last_t = None

    @property
    def members(self) -> frozenset[int] | None:
        """The latched member IDs (None before the first group)."""
        return self._members

    def update(self) -> Status:
        robot = self.read_input("robot")
        tracks = self.read_input("tracks")
        tracks = tuple(tracks) if isinstance(tracks, (tuple, list)) else ()
        if not isinstance(robot, RobotState):
            return self._stop("no robot state")
        if self._members is None:
            group = self.read_input("group")
            if isinstance(group, Group) and len(group) > 0:
                self._members = frozenset(group.members)
                log.info(f"{self.name}: accompanying {sorted(self._members)} (fixed from now on)")
            else:
                return self._stop("no group yet")
        live: list[Track] = [tr for tr in tracks if tr.id in self._members]
        now = self.clock.now()
        motion = group_motion(live, self._heading)
        if motion is None:
            self._set_output("members", Group(members=frozenset(), t=now))
            return self._stop(f"none of {sorted(self._members)} is tracked")
        walking = float(np.linalg.norm(motion.velocity)) > STANDING_SPEED_MPS
        if walking:
            self._heading = motion.heading
        if not self._side_fixed or self._sign is None:
            # the side is the robot's when the group first walks, and kept: re-deciding it every
            # tick would send the robot across the group whenever a force pushed it past the middle
            self._sign = side_sign(robot.position, motion, self._config.side)
            self._side_fixed = walking or self._config.side != "auto"
        dt = self.params.nominal_dt_s if self._last_t is None else now - self._last_t
        dt = min(max(dt, 0.0), self.params.max_dt_s)
        self._last_t = now
        obstacles = self.read_input("obstacles")
        points = np.asarray(obstacles, dtype=float) if obstacles is not None else np.zeros((0, 2))
        result = social_force_step(robot, motion, tracks, points, self._sign, dt, self._config, self._limits)
        self._send(result.command)
        self._set_output("members", Group(members=frozenset(tr.id for tr in live), t=now))
        self._set_output("goal", Goal(x=float(result.goal[0]), y=float(result.goal[1]),
                                      yaw=math.atan2(float(motion.heading[1]), float(motion.heading[0])),
                                      t=now, source="esfm"))
        f = result.total
        self.feedback_message = (f"beside {sorted(tr.id for tr in live)}; F=({f[0]:.2f}, {f[1]:.2f}) "
                                 f"cmd=({result.command.vx:.2f}, {result.command.vy:.2f}, {result.command.wz:.2f})")
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID:
            # preempted: the next activation integrates from its own first tick, not across the gap
            self._last_t = None


    def _stop(self, reason: str) -> Status:
        self._send(VelocityCommand.zero())
        self._last_t = None
        self.feedback_message = f"stopped: {reason}"
        return Status.FAILURE

    def _send(self, cmd: VelocityCommand) -> None:
        self._io.command(cmd)
        self._set_output("command", cmd)


__all__ = ["SideBySideSFM"]
