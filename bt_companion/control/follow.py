"""Follow one person: a point beside them, reached with proportional control and feed-forward.

The law behind the FollowNearest baseline, kept apart from py_trees so it is tested alone.
A deliberately simple controller: it follows *a person*, not the group, which is the failure
the paper's method fixes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bt_companion.model import STANDING_SPEED_MPS, RobotState, Track, VelocityCommand, wrap_angle
from bt_companion.settings import check_settings, setting

SIDES = ("auto", "left", "right")


@dataclass(frozen=True)
class FollowConfig:
    """Gains and limits of the follow law."""

    offset_m: float = setting(1.0, "distance beside the person", minimum=0.3, maximum=5.0)
    side: str = setting("auto", "which side to walk on", choices=SIDES)
    gain: float = setting(1.0, "proportional gain (1/s)", minimum=0.0, maximum=10.0)
    feedforward: float = setting(1.0, "share of the person's velocity added to the command", minimum=0.0,
                                 maximum=1.5)
    yaw_gain: float = setting(1.5, "heading gain (1/s)", minimum=0.0, maximum=10.0)
    max_speed_mps: float = setting(1.5, "speed limit of the command", minimum=0.0)

    def __post_init__(self) -> None:
        check_settings(self)


def beside_point(person: Track, robot_xy: np.ndarray, offset_m: float, side: str) -> np.ndarray:
    """A point ``offset_m`` to the side of the person, across their walking direction.

    The side is the one the robot is on (``auto``), so the robot never cuts in front of the
    person to reach the other side. Beside a standing person means ``offset_m`` from them
    toward the robot: a side defined from the robot's bearing would turn as the robot moves
    and make it circle the person.
    """
    p = person.position
    if person.speed <= STANDING_SPEED_MPS:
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


def follow_command(robot: RobotState, person: Track, config: FollowConfig) -> VelocityCommand:
    """Body-frame command toward the point beside ``person``, facing their walking direction.

    Odom velocity = feedforward * person velocity + gain * (target - robot), clipped to
    ``max_speed_mps``, then rotated into the body frame; yaw rate = yaw_gain * heading error
    (toward the person when they stand).
    """
    rxy = robot.position
    target = beside_point(person, rxy, config.offset_m, config.side)
    v = config.feedforward * person.velocity + config.gain * (target - rxy)
    speed = float(np.linalg.norm(v))
    if speed > config.max_speed_mps:
        v = v * (config.max_speed_mps / speed)
    c, s = math.cos(robot.yaw), math.sin(robot.yaw)
    vx, vy = c * v[0] + s * v[1], -s * v[0] + c * v[1]
    if person.speed > STANDING_SPEED_MPS:
        want = person.heading
    else:
        want = math.atan2(float(person.position[1] - rxy[1]), float(person.position[0] - rxy[0]))
    return VelocityCommand(float(vx), float(vy), config.yaw_gain * wrap_angle(want - robot.yaw))


__all__ = ["SIDES", "FollowConfig", "beside_point", "follow_command"]
