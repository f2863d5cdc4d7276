"""Extended social force side-by-side accompaniment: the law behind the ESFM baseline.

The robot is a social-force particle (Helbing & Molnar 1995), the way Ferrer, Garrell & Sanfeliu
(2013, "Robot companion: a social-force based approach with human awareness-navigation in
crowded environments", IROS) drive their robot companion, with the side-by-side goal that
Repiso et al. (2020, "People's adaptive side-by-side model evolved to accompany groups of
people by social robots") give a robot accompanying a *group*: a point beside the
group's centroid, across its walking direction. Per tick (odom frame, unit mass)::

    goal     = c + s (w + rho) l                       c: centroid of the members,
                                                       l: left of the group's heading,
                                                       w: the members' half-width across it,
                                                       s = +1 / -1: the robot's side
    v_d      = v_group + clip((goal - p) / T, v_max)   the desired velocity
    F_goal   = (v_d - v) / tau                         relaxation to it
    F_people = sum_i A exp((d - r_i) / B) w(phi_i) n_i   everyone, members included
    F_obs    = sum_k A_o exp((d_o - r_k) / B_o) w(phi_k) n_k   nearest point of each obstacle
    w(phi)   = lambda + (1 - lambda) (1 + cos phi) / 2   anisotropy: phi between the robot's
                                                       motion and the direction to the other
    F        = F_goal + gamma F_people + delta F_obs
    v+       = v + F dt, clipped to v_max              then into the body frame, within
                                                       MotionLimits; yaw turns to the heading

Parameter values and where they come from:

- Robot-person interaction, Ferrer et al. 2013 (values learned in their ECMR 2013 paper,
  "Social-aware robot navigation in urban environments", and used by the robot companion):
  k = 2.3 1/s, i.e. ``tau_s`` = 1/k = 0.43 s; A = 2.66 m/s^2, B = 0.79 m, lambda = 0.59,
  d = 0.4 m.
- Obstacles: Helbing & Molnar 1995's wall potential U = U0 exp(-r/R) with U0 = 10 m^2/s^2 and
  R = 0.2 m, whose force is (U0/R) exp(-r/R): A_o = 50 m/s^2, B_o = 0.2 m, d_o = 0 (r measured
  from the robot's centre, as Helbing measures it from the pedestrian's). Ferrer et al. use
  the same exponential form with their own values; we did not have them to hand.
- Side-by-side distance rho = 1.0 m to the outermost member: inside Hall's personal zone
  (0.45-1.2 m), where Repiso et al. place the robot beside the nearest companion. Their
  exact rho is not reproduced here; it is a setting.
- Force weights gamma = delta = 1 (the plain social-force sum).

Where this departs from the sources, and why:

- Ferrer's goal force is k (v0 e - v) toward a fixed destination at the desired speed v0.
  The side-by-side point moves with the group, so the desired velocity here is the group's
  velocity plus an approach term (goal - p)/T (``approach_time_s``, 1 s), capped at
  ``max_speed_mps``: the force vanishes when the robot is at the point and walking with the
  group, instead of overshooting it at v0.
- Ferrer predicts the accompanied person's destination; here the group's heading is its
  members' mean velocity (held when they stand), with no prediction.
- Obstacles arrive as LiDAR points, not objects: the points within ``obstacle_range_m`` are
  grouped by single linkage at ``obstacle_cluster_m`` and each group acts from its nearest
  point (Helbing's "nearest point of the wall"), so a wall of a thousand points pushes once.
- The anisotropy of obstacles uses the people's lambda (one perception model for both).
- The robot is omnidirectional (``model.VelocityCommand``: body vx, vy, wz), so the force's
  velocity is driven directly in both axes and the heading is free: it turns toward the
  group's heading with ``yaw_gain``, which Ferrer's differential robots could not do.

Kept from the sources on purpose, because the paper's comparison is about it: the members are
fixed when the robot starts accompanying (the skill latches them), the goal follows their
centroid, and a newcomer is just another person to be repelled by. This module imports
neither py_trees nor ROS.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from bt_companion.control.motion import MotionLimits
from bt_companion.model import STANDING_SPEED_MPS, RobotState, Track, VelocityCommand, wrap_angle
from bt_companion.settings import check_settings, setting

SIDES = ("auto", "left", "right")


@dataclass(frozen=True)
class SocialForceConfig:
    """The social-force particle: goal, repulsion from people and obstacles, integration."""

    side_distance_m: float = setting(1.0, "side-by-side distance from the outermost member (m; rho)",
                                     minimum=0.3, maximum=5.0)
    side: str = setting("auto", "which side of the group to walk on (auto: the robot's side)", choices=SIDES)
    tau_s: float = setting(0.43, "relaxation time toward the desired velocity (s; 1/k, Ferrer k = 2.3)",
                           minimum=0.05, maximum=5.0)
    approach_time_s: float = setting(1.0, "time to close the gap to the side-by-side point (s)",
                                     minimum=0.1, maximum=10.0)
    person_a: float = setting(2.66, "repulsion strength of a person (m/s^2; Ferrer A)", minimum=0.0)
    person_b: float = setting(0.79, "repulsion range of a person (m; Ferrer B)", above=0.0)
    person_d: float = setting(0.4, "robot-person contact distance (m; Ferrer d)", minimum=0.0)
    anisotropy: float = setting(0.59, "weight of what is behind the robot (0-1; Ferrer lambda)",
                                minimum=0.0, maximum=1.0)
    obstacle_a: float = setting(50.0, "repulsion strength of an obstacle (m/s^2; Helbing U0/R)", minimum=0.0)
    obstacle_b: float = setting(0.2, "repulsion range of an obstacle (m; Helbing R)", above=0.0)
    obstacle_d: float = setting(0.0, "robot-obstacle contact distance (m)", minimum=0.0)
    people_weight: float = setting(1.0, "weight of the people's repulsion (gamma)", minimum=0.0)
    obstacle_weight: float = setting(1.0, "weight of the obstacles' repulsion (delta)", minimum=0.0)
    people_range_m: float = setting(8.0, "people farther than this are ignored (m)", above=0.0)
    obstacle_range_m: float = setting(3.0, "obstacle points farther than this are ignored (m)", above=0.0)
    obstacle_cluster_m: float = setting(0.3, "points closer than this belong to one obstacle (m)", above=0.0)
    max_speed_mps: float = setting(1.5, "speed limit of the particle (m/s)", above=0.0)
    yaw_gain: float = setting(1.5, "heading gain toward the group's heading (1/s)", minimum=0.0, maximum=10.0)

    def __post_init__(self) -> None:
        check_settings(self)


def _finite_rows(points: np.ndarray) -> np.ndarray:
    """The (K, 2) rows of ``points`` whose coordinates are finite (any shape that is not is empty)."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[0] == 0 or pts.shape[1] < 2:
        return np.zeros((0, 2))
    pts = pts[:, :2]
    return pts[np.isfinite(pts).all(axis=1)]


def anisotropy_weight(motion: np.ndarray, toward: np.ndarray, lam: float) -> np.ndarray:
    """``lambda + (1 - lambda) (1 + cos phi) / 2`` for each unit row of ``toward`` (Helbing & Molnar).

    ``motion`` is the unit direction the robot moves in; ``toward`` the (K, 2) unit directions
    from the robot to each source. Ahead weighs 1, behind ``lambda``: a walker reacts to what it
    sees. A zero ``motion`` (no direction yet) weighs everything 1.
    """
    toward = np.atleast_2d(np.asarray(toward, dtype=float))
    if float(np.linalg.norm(motion)) < 1e-9:
        return np.ones(len(toward))
    cos_phi = np.clip(toward @ np.asarray(motion, dtype=float), -1.0, 1.0)
    return lam + (1.0 - lam) * 0.5 * (1.0 + cos_phi)


def exponential_repulsion(robot_xy: np.ndarray, sources: np.ndarray, motion: np.ndarray, a: float, b: float,
                          d: float, lam: float) -> np.ndarray:
    """Sum of ``a exp((d - r) / b) w(phi) n`` over the (K, 2) ``sources``; n points away from each.

    A source on top of the robot (r ~ 0) has no direction and is skipped: the gate and the
    stop radii handle contact, a NaN force would not.
    """
    src = _finite_rows(sources)
    if len(src) == 0:
        return np.zeros(2)
    away = np.asarray(robot_xy, dtype=float)[None, :] - src
    r = np.linalg.norm(away, axis=1)
    keep = r > 1e-6
    if not keep.any():
        return np.zeros(2)
    away, r = away[keep], r[keep]
    n = away / r[:, None]
    mag = a * np.exp((d - r) / b) * anisotropy_weight(motion, -n, lam)
    return (mag[:, None] * n).sum(axis=0)


def people_repulsion(robot_xy: np.ndarray, tracks: Sequence[Track], motion: np.ndarray,
                     config: SocialForceConfig) -> np.ndarray:
    """Repulsion from every tracked person within ``people_range_m`` (members and strangers alike).

    Ferrer's robot is repelled by the person it accompanies too; that is what keeps it beside
    rather than on top of them. Tracks with a non-finite position are skipped.
    """
    if not tracks:
        return np.zeros(2)
    pos = _finite_rows(np.array([[tr.x, tr.y] for tr in tracks], dtype=float))
    if len(pos) == 0:
        return np.zeros(2)
    near = np.linalg.norm(pos - np.asarray(robot_xy, dtype=float), axis=1) <= config.people_range_m
    return exponential_repulsion(robot_xy, pos[near], motion, config.person_a, config.person_b,
                                 config.person_d, config.anisotropy)


def obstacle_sources(robot_xy: np.ndarray, points: np.ndarray, range_m: float, cluster_m: float) -> np.ndarray:
    """The nearest point of each obstacle near the robot: (K, 2).

    Points within ``range_m`` are linked when closer than ``cluster_m`` (single linkage); each
    connected group is one obstacle, which pushes from its point nearest the robot, as
    Helbing's wall does from its nearest point. Without this a wall's many returns would each
    push and add up to a force that depends on the LiDAR's resolution.
    """
    pts = _finite_rows(points)
    if len(pts) == 0:
        return np.zeros((0, 2))
    r = np.linalg.norm(pts - np.asarray(robot_xy, dtype=float), axis=1)
    near = r <= range_m
    pts, r = pts[near], r[near]
    if len(pts) <= 1:
        return pts
    pairs = cKDTree(pts).query_pairs(cluster_m, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(pts), len(pts)))
    count, labels = connected_components(graph, directed=False)
    out = np.empty((count, 2))
    for k in range(count):
        idx = np.flatnonzero(labels == k)
        out[k] = pts[idx[np.argmin(r[idx])]]
    return out


def obstacle_repulsion(robot_xy: np.ndarray, points: np.ndarray, motion: np.ndarray,
                       config: SocialForceConfig) -> np.ndarray:
    """Repulsion from the obstacle points (DetectPeople's non-person returns), one push per obstacle."""
    sources = obstacle_sources(robot_xy, points, config.obstacle_range_m, config.obstacle_cluster_m)
    return exponential_repulsion(robot_xy, sources, motion, config.obstacle_a, config.obstacle_b,
                                 config.obstacle_d, config.anisotropy)


@dataclass(frozen=True)
class GroupMotion:
    """What the attraction needs of the group: centroid, mean velocity, unit heading, half-width."""

    centroid: np.ndarray
    velocity: np.ndarray
    heading: np.ndarray
    half_width: float


def group_motion(members: Sequence[Track], fallback_heading: np.ndarray | None = None) -> GroupMotion | None:
    """Centroid, mean velocity and heading of the members (finite ones); None when none is usable.

    The heading is the mean velocity's direction while the group walks; when it stands it is
    ``fallback_heading`` (the last one, which the skill keeps), else +x. The half-width is
    how far the members spread across the heading from the centroid.
    """
    rows = [(tr.x, tr.y, tr.vx, tr.vy) for tr in members]
    data = np.array(rows, dtype=float).reshape(-1, 4)
    data = data[np.isfinite(data[:, :2]).all(axis=1)]
    if len(data) == 0:
        return None
    vel_rows = data[:, 2:]
    vel_rows = np.where(np.isfinite(vel_rows), vel_rows, 0.0)
    centroid = data[:, :2].mean(axis=0)
    velocity = vel_rows.mean(axis=0)
    speed = float(np.linalg.norm(velocity))
    if speed > STANDING_SPEED_MPS:
        heading = velocity / speed
    elif fallback_heading is not None and float(np.linalg.norm(fallback_heading)) > 1e-9:
        heading = np.asarray(fallback_heading, dtype=float) / float(np.linalg.norm(fallback_heading))
    else:
        heading = np.array([1.0, 0.0])
    left = np.array([-heading[1], heading[0]])
    half_width = float(np.max(np.abs((data[:, :2] - centroid) @ left)))
    return GroupMotion(centroid=centroid, velocity=velocity, heading=heading, half_width=half_width)


def side_sign(robot_xy: np.ndarray, group: GroupMotion, side: str) -> float:
    """+1 for the group's left, -1 for its right; ``auto`` is the side the robot is on (ties: right).

    The robot never crosses the group's path to reach the other side.
    """
    if side == "left":
        return 1.0
    if side == "right":
        return -1.0
    left = np.array([-group.heading[1], group.heading[0]])
    return 1.0 if float((np.asarray(robot_xy, dtype=float) - group.centroid) @ left) > 0.0 else -1.0


def side_by_side_goal(group: GroupMotion, sign: float, config: SocialForceConfig) -> np.ndarray:
    """The point beside the centroid, ``half_width + side_distance_m`` across the heading on ``sign``'s side."""
    left = np.array([-group.heading[1], group.heading[0]])
    return group.centroid + sign * (group.half_width + config.side_distance_m) * left


def desired_velocity(robot_xy: np.ndarray, goal: np.ndarray, group_velocity: np.ndarray,
                     config: SocialForceConfig) -> np.ndarray:
    """The group's velocity plus ``(goal - p) / approach_time_s``, no faster than ``max_speed_mps``."""
    v = np.asarray(group_velocity, dtype=float) + (np.asarray(goal, dtype=float) - robot_xy) / config.approach_time_s
    speed = float(np.linalg.norm(v))
    if speed > config.max_speed_mps:
        v = v * (config.max_speed_mps / speed)
    return v


def attraction(v_desired: np.ndarray, v: np.ndarray, tau_s: float) -> np.ndarray:
    """Helbing's driving force ``(v_desired - v) / tau``: relax the velocity toward the desired one."""
    return (np.asarray(v_desired, dtype=float) - np.asarray(v, dtype=float)) / tau_s


def motion_direction(robot: RobotState) -> np.ndarray:
    """Unit direction the robot moves in (its velocity; its heading while it stands): the anisotropy's 'ahead'."""
    v = np.array(robot.world_velocity(), dtype=float)
    speed = float(np.linalg.norm(v))
    if math.isfinite(speed) and speed > STANDING_SPEED_MPS:
        return v / speed
    return np.array([math.cos(robot.yaw), math.sin(robot.yaw)])


@dataclass(frozen=True)
class ForceResult:
    """One step of the law: the forces (m/s^2, odom), the goal, and the command to send."""

    command: VelocityCommand
    goal: np.ndarray
    goal_force: np.ndarray
    people_force: np.ndarray
    obstacle_force: np.ndarray

    @property
    def total(self) -> np.ndarray:
        return self.goal_force + self.people_force + self.obstacle_force


def velocity_command(robot: RobotState, force: np.ndarray, heading: np.ndarray, dt: float,
                     config: SocialForceConfig, limits: MotionLimits) -> VelocityCommand:
    """Integrate the force one step (``v + F dt``) and express it as a body-frame command within ``limits``.

    The odom velocity is capped at ``max_speed_mps``, rotated into the body frame, and each
    body axis is held within one step of acceleration from the measured velocity and within the
    speed limits (``vx_min``..``vx_max``, ``|vy| <= vy_max``); the yaw rate turns toward
    ``heading`` within ``wz_max`` and the yaw acceleration. Anything non-finite gives zero.
    """
    v = np.array(robot.world_velocity(), dtype=float)
    v_next = v + np.asarray(force, dtype=float) * dt
    speed = float(np.linalg.norm(v_next))
    if speed > config.max_speed_mps:
        v_next = v_next * (config.max_speed_mps / speed)
    c, s = math.cos(robot.yaw), math.sin(robot.yaw)
    body = np.array([c * v_next[0] + s * v_next[1], -s * v_next[0] + c * v_next[1]])
    want_yaw = math.atan2(float(heading[1]), float(heading[0]))
    wz = config.yaw_gain * wrap_angle(want_yaw - robot.yaw)
    cmd = np.array([body[0], body[1], wz])
    now = np.array([robot.vx, robot.vy, robot.wz], dtype=float)
    if np.isfinite(now).all():
        step = limits.a_max * dt
        cmd = np.clip(cmd, now - step, now + step)
    cmd = limits.clamp_velocity(cmd)
    if not np.isfinite(cmd).all():
        return VelocityCommand.zero()
    return VelocityCommand(float(cmd[0]), float(cmd[1]), float(cmd[2]))


def social_force_step(robot: RobotState, group: GroupMotion, tracks: Sequence[Track], obstacles: np.ndarray,
                      sign: float, dt: float, config: SocialForceConfig, limits: MotionLimits) -> ForceResult:
    """One tick of the ESFM: goal beside the group, the three forces, and the command they give.

    ``sign`` is the side (``side_sign``), ``dt`` the step the force acts over (the tick
    period). A robot state that is not finite gives a zero command and zero forces.
    """
    rxy = robot.position
    zero = np.zeros(2)
    goal = side_by_side_goal(group, sign, config)
    v = np.array(robot.world_velocity(), dtype=float)
    if not (np.isfinite(rxy).all() and np.isfinite(v).all() and math.isfinite(robot.yaw)):
        return ForceResult(VelocityCommand.zero(), goal, zero, zero, zero)
    motion = motion_direction(robot)
    f_goal = attraction(desired_velocity(rxy, goal, group.velocity, config), v, config.tau_s)
    f_people = config.people_weight * people_repulsion(rxy, tracks, motion, config)
    f_obs = config.obstacle_weight * obstacle_repulsion(rxy, obstacles, motion, config)
    command = velocity_command(robot, f_goal + f_people + f_obs, group.heading, dt, config, limits)
    return ForceResult(command, goal, f_goal, f_people, f_obs)


__all__ = [
    "SIDES", "ForceResult", "GroupMotion", "SocialForceConfig", "anisotropy_weight", "attraction",
    "desired_velocity", "exponential_repulsion", "group_motion", "motion_direction", "obstacle_repulsion",
    "obstacle_sources", "people_repulsion", "side_by_side_goal", "side_sign", "social_force_step",
    "velocity_command",
]
