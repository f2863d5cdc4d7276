"""A minimal kinematic closed loop: a perfect omnidirectional base and constant-velocity people.

Why it exists: the controller's guarantees (the CBF condition on the command sent, no
wall crossing, convergence) are statements about the closed loop, and checking them
through pybullet would make the control tests slow and dependent on the simulator. This
loop applies each command for exactly one step with the same Euler rule the controller
plans with, so a test failure points at the controller, not at model mismatch.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from bt_companion.control.cbf import cbf_margin
from bt_companion.control.costmap import LocalCostmap
from bt_companion.control.motion import step_pose
from bt_companion.control.mppi import MPPICBF, ControlResult
from bt_companion.model import Goal, RobotState, Track


@dataclass
class Walker:
    """A person walking at constant velocity from ``start`` (odom, m and m/s)."""

    id: int
    start: tuple[float, float]
    velocity: tuple[float, float]

    def at(self, t: float) -> np.ndarray:
        return np.asarray(self.start) + t * np.asarray(self.velocity)

    def track(self, t: float) -> Track:
        x, y = self.at(t)
        return Track(id=self.id, t=t, x=float(x), y=float(y), vx=self.velocity[0], vy=self.velocity[1])


@dataclass
class LoopLog:
    """What happened at each step of a closed-loop run."""

    poses: list[tuple[float, float, float]] = field(default_factory=list)
    results: list[ControlResult] = field(default_factory=list)
    margins: list[np.ndarray] = field(default_factory=list)  # per step, per walker

    @property
    def positions(self) -> np.ndarray:
        return np.array([p[:2] for p in self.poses])


def run_loop(
    controller: MPPICBF,
    start: tuple[float, float, float],
    goal: Goal | Callable[[float], Goal],
    steps: int,
    walkers: tuple[Walker, ...] = (),
    costmap: LocalCostmap | None = None,
) -> LoopLog:
    """Drive ``steps`` control periods; record poses, results and the true CBF margins.

    The margin is computed from the walkers' true positions and the pose the command
    actually produced, independently of the controller's own bookkeeping.
    """
    cfg = controller.config
    dt, radius, gamma = cfg.dt, cfg.person_radius, cfg.cbf_gamma
    pose = start
    v = np.zeros(3)
    log = LoopLog(poses=[pose])
    for i in range(steps):
        t = i * dt
        robot = RobotState(t=t, x=pose[0], y=pose[1], yaw=pose[2], vx=v[0], vy=v[1], wz=v[2])
        g = goal(t) if callable(goal) else goal
        result = controller.command(robot, g, tuple(w.track(t) for w in walkers), costmap)
        v = np.array([result.command.vx, result.command.vy, result.command.wz])
        new_pose = step_pose(pose, v, dt)
        if walkers:
            p0 = np.array([w.at(t) for w in walkers])
            p1 = np.array([w.at(t + dt) for w in walkers])
            log.margins.append(cbf_margin(np.array(pose[:2]), np.array(new_pose[:2]), p0, p1, radius, gamma))
        pose = new_pose
        log.poses.append(pose)
        log.results.append(result)
    return log
