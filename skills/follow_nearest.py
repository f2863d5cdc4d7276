"""FollowNearest: drive to a point beside the nearest person with plain proportional control.

A deliberately simple baseline. It exercises the simulator end to end (sensors -> tracks ->
command) before the companion exists, and it shows the failure the paper's method fixes: it
follows *a person*, not the group, so it goes wherever the nearest person goes.
"""

from __future__ import annotations

import math

import numpy as np
import py_trees
from py_trees.ports import PortInformation

from bt_companion.model import RobotState, Track, VelocityCommand
from bt_companion.tree.context import Context
from bt_companion.tree.skill import Param, Skill

Status = py_trees.common.Status


def beside_point(person: Track, robot_xy: np.ndarray, offset_m: float, side: str) -> np.ndarray:
    """A point ``offset_m`` to the side of the person, across their walking direction.

    The side is the one the robot is on (``auto``), so the robot never cuts in front of the
    person to reach the other side. Beside a standing person means ``offset_m`` from them
    toward the robot: a side defined from the robot's bearing would turn as the robot moves
    and make it circle the person.
    """
    p = person.position
    if person.speed <= 0.2:
        # standing: keep offset_m from them on the line to the robot ("beside" has no direction)
        to_robot = robot_xy - p
        n = float(np.linalg.norm(to_robot))
        return p + offset_m * (to_robot / n if n > 1e-6 else np.array([-1.0, 0.0]))
    heading = person.velocity / person.speed
    left = np.array([-heading[1], heading[0]])
    if side == "left":
        sign = 1.0
    elif side == "right":
        sign = -1.0
    else:
        sign = 1.0 if float((robot_xy - p) @ left) >= 0.0 else -1.0
    return p + sign * offset_m * left


class FollowNearest(Skill):
    """Drive to a point beside the nearest person (proportional control with velocity feed-forward).

    Command (odom) = feedforward * person velocity + gain * (target - robot), clipped to
    ``max_speed_mps``, rotated into the body frame; the robot turns to face the person's
    walking direction. FAILURE (and a zero command) when there is nobody to follow.
    """

    INPUT_PORTS = {
        "tracks": PortInformation(data_type=tuple, required=True, description="tracked people (model.Track)"),
        "robot": PortInformation(data_type=RobotState, required=True, description="robot state in odom"),
    }
    OUTPUT_PORTS = {
        "command": PortInformation(data_type=VelocityCommand, required=False, description="the command sent"),
    }
    PARAMETERS = {
        "offset_m": Param(float, default=1.0, minimum=0.3, maximum=5.0, description="distance beside the person"),
        "side": Param(str, default="auto", choices=("auto", "left", "right"), description="which side to walk on"),
        "gain": Param(float, default=1.0, minimum=0.0, maximum=10.0, description="proportional gain (1/s)"),
        "feedforward": Param(float, default=1.0, minimum=0.0, maximum=1.5,
                             description="share of the person's velocity added to the command"),
        "yaw_gain": Param(float, default=1.5, minimum=0.0, maximum=10.0, description="heading gain (1/s)"),
        "max_speed_mps": Param(float, default=1.5, minimum=0.0, description="speed limit of the command"),
    }

    def on_setup(self, context: Context) -> None:
        if context.io is None:
            raise RuntimeError(f"{self.name}: the run context has no robot io")
        self._io = context.io

    def update(self) -> Status:
        tracks = self.read_input("tracks") or ()
        robot: RobotState | None = self.read_input("robot")
        if robot is None or not tracks:
            self._send(VelocityCommand.zero())
            self.feedback_message = "nobody to follow" if robot is not None else "no robot state"
            return Status.FAILURE
        rxy = robot.position
        nearest = min(tracks, key=lambda tr: float(np.linalg.norm(tr.position - rxy)))
        p = self.params
        target = beside_point(nearest, rxy, p.offset_m, p.side)
        v = p.feedforward * nearest.velocity + p.gain * (target - rxy)
        speed = float(np.linalg.norm(v))
        if speed > p.max_speed_mps:
            v *= p.max_speed_mps / speed
        c, s = math.cos(robot.yaw), math.sin(robot.yaw)
        vx, vy = c * v[0] + s * v[1], -s * v[0] + c * v[1]
        want = nearest.heading if nearest.speed > 0.2 else math.atan2(*(nearest.position - rxy)[::-1])
        err = (want - robot.yaw + math.pi) % (2 * math.pi) - math.pi
        self._send(VelocityCommand(vx, vy, p.yaw_gain * err))
        self.feedback_message = f"following {nearest.id}"
        return Status.RUNNING

    def _send(self, cmd: VelocityCommand) -> None:
        self._io.command(cmd)
        self._set_output("command", cmd)
