"""Individual following: one target person, a goal at a fixed offset from them.

The law behind the ``mppi_follow`` baseline (skill ``FollowPerson``, tree
``trees/mppi_follow.yaml``), kept apart from py_trees so it is tested alone.

Source: the "MPPI (individual following)" baseline of Vu & Liu, "Adaptive Companionship for
Group-Following Robots" (their reference [iccre], Table I): a single-person companion driven
by the same MPPI controller as the proposed method, run on a group "to investigate whether
behaviours designed for single-person accompaniment can generalise to group settings". The
paper gives no more detail than that, so what follows is our reading of it:

* **One target.** The target is the companion-group member nearest the robot at the first
  moment a group is known (the group comes from the same IdentifyGroup as the companion's,
  and is used for that one choice only). After that there is no group, no membership and no
  interaction space: the target is kept however the others move, and everyone else is only
  an obstacle (the MPPI-CBF protects all tracks alike).
* **A fixed offset.** The goal is ``offset_back_m`` behind and ``offset_side_m`` beside the
  target, in the frame of its walking direction; the side is the robot's side at the
  moment the target starts walking, then kept (a fixed offset, not a side that flips as
  the robot moves). The goal faces the target's heading; a target that stops keeps its last
  walking heading. Before the target has ever walked, the goal is at the same distance from
  it toward the robot.
* **Obstacles.** Where the offset point is within ``obstacle_clearance_m`` of an obstacle
  point (where the MPPI-CBF would refuse it as a goal inside an obstacle and stop), the goal
  moves to the other side of the target, else straight behind it at the same distance, and
  returns to its side once that is clear: the paper reports its MPPI baseline "switching
  sides to avoid obstacles" in S2. With every candidate blocked, the clearest of the three.
  The default 0.6 m is about where the MPPI-CBF (robot radius 0.4 m, tau 50) starts to
  refuse a goal.
* **Tracking the target's ID.** A single-person follower must survive its tracker's ID
  switches (a LiDAR track lost behind another member and re-born with a new ID). Where the
  paper's baseline rides on its detector's IDs, we re-acquire: while the target's ID is
  missing its position is predicted at its last velocity for ``coast_s`` (and followed),
  and the nearest *new* track within ``reacquire_gate_m`` of the prediction becomes the
  target. "New" means not among the IDs seen beside the target at its last sighting: such a
  track is someone else, and taking it would be a silent switch of person the baseline
  does not make. After ``coast_s`` unseen, the target is given up and the follower stops
  for good (an individual follower has nobody else to follow).

Where it departs from the paper: the offsets, the re-acquisition gate and the coasting are
ours (the paper names none); the controller is this project's MPPI-CBF unchanged, with the
paper's tracking weights and CBF radius.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bt_companion.model import STANDING_SPEED_MPS, Track
from bt_companion.settings import check_settings, setting

SIDES = ("auto", "left", "right")


@dataclass(frozen=True)
class PersonFollowingConfig:
    """Where the goal sits relative to the target, and how a lost target is found again."""

    offset_back_m: float = setting(0.0, "goal distance behind the target along its heading (m; negative: "
                                        "ahead)", minimum=-3.0, maximum=5.0)
    offset_side_m: float = setting(1.2, "goal distance beside the target across its heading (m)",
                                   minimum=0.0, maximum=5.0)
    side: str = setting("auto", "side of the target to walk on: auto (the robot's side when the target "
                                "first walks, then kept), left or right", choices=SIDES)
    reacquire_gate_m: float = setting(1.0, "a lost target is re-acquired only by a new track this close to "
                                           "its predicted position (m)", above=0.0, maximum=5.0)
    coast_s: float = setting(3.0, "how long a lost target is predicted and followed before it is given "
                                  "up (s)", minimum=0.0, maximum=30.0)
    obstacle_clearance_m: float = setting(0.6, "an offset point this close to an obstacle point is blocked: "
                                               "the other side, then straight behind, is tried (m)",
                                          minimum=0.0, maximum=3.0)

    def __post_init__(self) -> None:
        check_settings(self)
        if math.hypot(self.offset_back_m, self.offset_side_m) < 0.3:
            raise ValueError("PersonFollowingConfig.offset_side_m: the offset (offset_back_m, offset_side_m) "
                             "must be at least 0.3 m long; a goal on the target is inside its intimate zone")


@dataclass(frozen=True)
class FollowStep:
    """One decision of the follower: the goal (or None), who it is about and why.

    ``status`` is ``following`` (the target is in view), ``coasting`` (predicted while its ID
    is missing), ``reacquired`` (a new ID taken as the target this step), ``waiting`` (no
    group yet, or no member in view to choose from) or ``lost`` (given up).
    """

    status: str
    target_id: int | None
    goal_xy: np.ndarray | None = None
    yaw: float | None = None
    message: str = ""
    velocity: tuple[float, float] = (0.0, 0.0)  # how the goal moves: with the target (0 while standing)


def nearest_member(robot_xy: np.ndarray, tracks: tuple[Track, ...], members: frozenset[int]) -> Track | None:
    """The group member in view nearest the robot (ties: the lower ID), or None."""
    candidates = [tr for tr in tracks if tr.id in members]
    if not candidates:
        return None
    return min(candidates, key=lambda tr: (float(np.linalg.norm(tr.position - robot_xy)), tr.id))


def offset_goal(position: np.ndarray, heading: float | None, robot_xy: np.ndarray, side_sign: float,
                config: PersonFollowingConfig) -> tuple[np.ndarray, float | None]:
    """The goal at the configured offset from a person at ``position`` walking along ``heading``.

    ``heading`` None (the person has never walked): the goal is the offset's length from
    them toward the robot, with no yaw, because "behind" and "beside" mean nothing yet.
    """
    if heading is None:
        to_robot = robot_xy - position
        n = float(np.linalg.norm(to_robot))
        direction = to_robot / n if n > 1e-6 else np.array([-1.0, 0.0])
        return position + math.hypot(config.offset_back_m, config.offset_side_m) * direction, None
    forward = np.array([math.cos(heading), math.sin(heading)])
    left = np.array([-forward[1], forward[0]])
    goal = position - config.offset_back_m * forward + side_sign * config.offset_side_m * left
    return goal, heading


def clear_goal(position: np.ndarray, heading: float | None, robot_xy: np.ndarray, side_sign: float,
               obstacles: np.ndarray | None, config: PersonFollowingConfig) -> tuple[np.ndarray, float | None]:
    """The offset goal, else the first clear of the other side and straight behind, else the clearest.

    (See the module docstring.) "Clear" is farther than ``obstacle_clearance_m`` from every
    obstacle point.
    """
    goal, yaw = offset_goal(position, heading, robot_xy, side_sign, config)
    pts = points_2d(obstacles)
    if heading is None or len(pts) == 0 or config.obstacle_clearance_m <= 0.0:
        return goal, yaw
    other, _ = offset_goal(position, heading, robot_xy, -side_sign, config)
    behind = position - math.hypot(config.offset_back_m, config.offset_side_m) * np.array(
        [math.cos(heading), math.sin(heading)])
    candidates = (goal, other, behind)
    clearances = [float(np.min(np.linalg.norm(pts - xy[None, :], axis=1))) for xy in candidates]
    for xy, clearance in zip(candidates, clearances, strict=True):
        if clearance > config.obstacle_clearance_m:
            return xy, yaw
    return candidates[int(np.argmax(clearances))], yaw


def points_2d(obstacles: np.ndarray | None) -> np.ndarray:
    """Obstacle points as an (K, 2) array of x, y (any further columns dropped; None: none)."""
    if obstacles is None:
        return np.zeros((0, 2))
    pts = np.asarray(obstacles, dtype=float)
    if pts.size == 0:
        return np.zeros((0, 2))
    pts = np.atleast_2d(pts)
    return pts[:, :2]


def side_sign_for(config: PersonFollowingConfig, position: np.ndarray, heading: float,
                  robot_xy: np.ndarray) -> float:
    """+1 (left of the person's heading) or -1 (right): forced, or the robot's side for ``auto``."""
    if config.side == "left":
        return 1.0
    if config.side == "right":
        return -1.0
    left = np.array([-math.sin(heading), math.cos(heading)])
    return 1.0 if float((robot_xy - position) @ left) >= 0.0 else -1.0


class PersonFollower:
    """The follower's memory: which person is the target, its side and last walking heading.

    ``step`` is called once a tick with the robot's position, the tracks and the believed
    group (None until one is known; it is read only until the target is chosen).
    """

    def __init__(self, config: PersonFollowingConfig | None = None) -> None:
        self.config = config or PersonFollowingConfig()
        self.reset()

    def reset(self) -> None:
        """Forget the target: the next step with a group chooses again."""
        self.target_id: int | None = None
        self.given_up = False
        self._side: float | None = None
        self._heading: float | None = None
        self._last: Track | None = None  # the last sighting of the target
        self._beside_last: frozenset[int] = frozenset()  # the other IDs in view at that sighting

    @property
    def heading(self) -> float | None:
        """The target's last walking heading (None until it has walked)."""
        return self._heading

    def step(self, t: float, robot_xy: np.ndarray, tracks: tuple[Track, ...],
             members: frozenset[int] | None, obstacles: np.ndarray | None = None) -> FollowStep:
        """This tick's goal at the offset from the target (choosing it first, if need be)."""
        robot_xy = np.asarray(robot_xy, dtype=float)
        if self.given_up:
            return FollowStep("lost", self.target_id, message=f"target {self.target_id} lost")
        if self.target_id is None:
            if members is None:
                return FollowStep("waiting", None, message="no group yet")
            chosen = nearest_member(robot_xy, tracks, members)
            if chosen is None:
                return FollowStep("waiting", None, message="no group member in view")
            self.target_id = chosen.id
        status = "following"
        target = next((tr for tr in tracks if tr.id == self.target_id), None)
        if target is None:
            target, status = self._find_lost(t, tracks)
            if target is None:
                return FollowStep("lost", self.target_id, message=f"target {self.target_id} unseen for "
                                                                  f"over {self.config.coast_s:g} s")
        if status != "coasting":
            self._last = target
            self._beside_last = frozenset(tr.id for tr in tracks if tr.id != target.id)
        if target.speed > STANDING_SPEED_MPS:
            self._heading = target.heading
            if self._side is None:
                self._side = side_sign_for(self.config, target.position, self._heading, robot_xy)
        goal, yaw = clear_goal(target.position, self._heading, robot_xy, self._side or 1.0, obstacles, self.config)
        moving = target.speed > STANDING_SPEED_MPS and bool(np.all(np.isfinite(target.velocity)))
        velocity = (float(target.velocity[0]), float(target.velocity[1])) if moving else (0.0, 0.0)
        return FollowStep(status, self.target_id, goal, yaw, message=f"{status} {self.target_id}", velocity=velocity)

    def _find_lost(self, t: float, tracks: tuple[Track, ...]) -> tuple[Track | None, str]:
        """The target re-acquired (a new track near its prediction), predicted, or None when given up."""
        last = self._last
        if last is None or t - last.t > self.config.coast_s:
            self.given_up = True
            return None, "lost"
        dt = max(0.0, t - last.t)
        predicted = last.position + last.velocity * dt
        fresh = [tr for tr in tracks if tr.id not in self._beside_last]
        near = [(float(np.linalg.norm(tr.position - predicted)), tr.id, tr) for tr in fresh]
        near = [item for item in near if item[0] <= self.config.reacquire_gate_m]
        if near:
            _, _, found = min(near, key=lambda item: (item[0], item[1]))
            self.target_id = found.id
            return found, "reacquired"
        ghost = Track(id=last.id, t=t, x=float(predicted[0]), y=float(predicted[1]), vx=last.vx, vy=last.vy)
        return ghost, "coasting"


__all__ = [
    "SIDES",
    "FollowStep",
    "PersonFollower",
    "PersonFollowingConfig",
    "clear_goal",
    "nearest_member",
    "offset_goal",
    "points_2d",
    "side_sign_for",
]
