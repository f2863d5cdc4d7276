"""An AgileX Scout Mini-like omnidirectional base: body-frame velocity commands with limits, odometry.

The base is kinematic: the commanded body velocity (vx, vy, wz) is clipped to the speed
limits, the actual velocity moves toward it no faster than the acceleration limits allow (a
real base's motor controllers do the same), and the pose is integrated exactly for constant
body velocity over the step. A command older than ``command_timeout_s`` is treated as zero,
like a base driver's watchdog, so a tree that stops ticking stops the robot. A command beyond
the speed or yaw-rate limits (or not finite) is counted in ``limit_violations``: the base clips
it, but a controller that asks for more than the base can do is planning with the wrong limits.

Odometry integrates the measured body velocity; with ``odom_noise`` > 0 each measured
component gets Gaussian noise proportional to its magnitude (wheel slip), so the odom frame
drifts from the world frame as it does on a real robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bt_companion.model import RobotState, VelocityCommand, wrap_angle


@dataclass(frozen=True)
class BaseLimits:
    """Velocity and acceleration limits of the base."""

    max_speed_mps: float = 1.5
    max_accel_mps2: float = 1.5
    max_yaw_rate_rps: float = 2.0
    max_yaw_accel_rps2: float = 4.0
    command_timeout_s: float = 0.5


def _integrate(x: float, y: float, yaw: float, vx: float, vy: float, wz: float, dt: float) -> tuple[float, ...]:
    """Exact pose after dt at constant body velocity (an arc; a line when wz = 0)."""
    if abs(wz) < 1e-9:
        c, s = math.cos(yaw), math.sin(yaw)
        return x + (c * vx - s * vy) * dt, y + (s * vx + c * vy) * dt, yaw
    yaw1 = yaw + wz * dt
    s0, c0, s1, c1 = math.sin(yaw), math.cos(yaw), math.sin(yaw1), math.cos(yaw1)
    # integral of R(yaw(t)) [vx, vy] dt
    dx = (vx * (s1 - s0) + vy * (c1 - c0)) / wz
    dy = (vx * (c0 - c1) + vy * (s1 - s0)) / wz
    return x + dx, y + dy, yaw1


class Robot:
    """The base's true pose in the world, its actual velocity and its odometry."""

    def __init__(self, start: tuple[float, float, float], limits: BaseLimits, odom_noise: float = 0.0,
                 rng: np.random.Generator | None = None) -> None:
        self.limits = limits
        self.x, self.y, self.yaw = start
        self.vx = self.vy = self.wz = 0.0
        self.cmd = VelocityCommand.zero()
        self.cmd_t = -math.inf
        self.odom_noise = odom_noise
        self.rng = rng or np.random.default_rng(0)
        # odometry starts at the true start pose, so odom == world until noise makes them drift
        self.ox, self.oy, self.oyaw = start
        self.mvx = self.mvy = self.mwz = 0.0
        self.commands = 0
        self.limit_violations = 0  # commands beyond the base's speed or yaw-rate limits, or not finite

    def command(self, cmd: VelocityCommand, t: float) -> None:
        """Take a new command at time t; it is clipped to the limits when applied."""
        lim = self.limits
        if not all(math.isfinite(v) for v in (cmd.vx, cmd.vy, cmd.wz)):
            cmd = VelocityCommand.zero()
            self.limit_violations += 1
        elif math.hypot(cmd.vx, cmd.vy) > lim.max_speed_mps + 1e-6 or abs(cmd.wz) > lim.max_yaw_rate_rps + 1e-6:
            self.limit_violations += 1
        self.cmd = cmd
        self.cmd_t = t
        self.commands += 1

    def target(self, t: float) -> tuple[float, float, float]:
        """The command in force at time t, clipped to the velocity limits."""
        lim = self.limits
        if t - self.cmd_t > lim.command_timeout_s:
            return 0.0, 0.0, 0.0
        vx, vy = self.cmd.vx, self.cmd.vy
        speed = math.hypot(vx, vy)
        if speed > lim.max_speed_mps:
            vx, vy = vx * lim.max_speed_mps / speed, vy * lim.max_speed_mps / speed
        wz = max(-lim.max_yaw_rate_rps, min(lim.max_yaw_rate_rps, self.cmd.wz))
        return vx, vy, wz

    def propose(self, t: float, dt: float) -> tuple[float, float, float, float, float, float]:
        """Pose and velocity after dt (not yet applied: the sim checks it against obstacles first)."""
        lim = self.limits
        tvx, tvy, twz = self.target(t)
        dvx, dvy = tvx - self.vx, tvy - self.vy
        dv = math.hypot(dvx, dvy)
        max_dv = lim.max_accel_mps2 * dt
        if dv > max_dv:
            dvx, dvy = dvx * max_dv / dv, dvy * max_dv / dv
        vx, vy = self.vx + dvx, self.vy + dvy
        dw = max(-lim.max_yaw_accel_rps2 * dt, min(lim.max_yaw_accel_rps2 * dt, twz - self.wz))
        wz = self.wz + dw
        # integrate with the mean of old and new velocity (trapezoid) for accuracy under acceleration
        x, y, yaw = _integrate(self.x, self.y, self.yaw, 0.5 * (self.vx + vx), 0.5 * (self.vy + vy),
                               0.5 * (self.wz + wz), dt)
        return x, y, yaw, vx, vy, wz

    def apply(self, pose_vel: tuple[float, float, float, float, float, float], dt: float) -> None:
        """Commit a proposed state and update odometry from the (noisy) measured velocity."""
        self.x, self.y, yaw, self.vx, self.vy, self.wz = pose_vel
        self.yaw = wrap_angle(yaw)
        mvx, mvy, mwz = self.vx, self.vy, self.wz
        if self.odom_noise > 0:
            n = self.rng.normal(0.0, self.odom_noise, size=3)
            mvx += n[0] * abs(mvx)
            mvy += n[1] * abs(mvy)
            mwz += n[2] * (abs(mwz) + 0.05 * math.hypot(mvx, mvy))  # slip also turns the base
        self.mvx, self.mvy, self.mwz = mvx, mvy, mwz
        self.ox, self.oy, oyaw = _integrate(self.ox, self.oy, self.oyaw, mvx, mvy, mwz, dt)
        self.oyaw = wrap_angle(oyaw)

    def block(self) -> None:
        """The proposed motion was into an obstacle: the base stays where it is and stops."""
        self.vx = self.vy = self.wz = 0.0
        self.mvx = self.mvy = self.mwz = 0.0

    def state(self, t: float) -> RobotState:
        """What odometry reports: the pose in odom and the measured body velocity."""
        return RobotState(t=t, x=self.ox, y=self.oy, yaw=self.oyaw, vx=self.mvx, vy=self.mvy, wz=self.mwz)

    def world_to_odom(self, odom_pose: tuple[float, float, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Rotation (2, 2) and translation (2,) that map world points to odom points.

        ``odom_pose`` (default: the odometry's) is where odometry says the base is: with a frozen
        odometry the map is the one that puts the true base there.
        """
        ox, oy, oyaw = (self.ox, self.oy, self.oyaw) if odom_pose is None else odom_pose
        dyaw = oyaw - self.yaw
        c, s = math.cos(dyaw), math.sin(dyaw)
        rot = np.array([[c, -s], [s, c]])
        trans = np.array([ox, oy]) - rot @ np.array([self.x, self.y])
        return rot, trans
