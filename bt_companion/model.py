"""Plain data shared by every layer: perception, reasoning, control, the sim and ROS.

These are deliberately dumb dataclasses with no behaviour beyond small derived
properties, so that the core modules can pass them around without importing
py_trees, ROS or pybullet, and tests can build them by hand.

Frames follow REP 103: x forward, y left, yaw counter-clockwise in radians. Positions
are in the ``odom`` frame unless a field says otherwise; velocities of people are in
``odom``; robot commands are in the robot's body frame (what a base driver takes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# Below this speed a person (or a group's mean) stands: its velocity is sensor noise and it
# has no heading to walk along. People walk at 1.1-1.4 m/s; tracker noise on a standing
# person is under 0.1 m/s.
STANDING_SPEED_MPS = 0.2


def wrap_angle(angle: float) -> float:
    """The same direction in (-pi, pi]: differences of headings must not jump by 2 pi."""
    return math.atan2(math.sin(angle), math.cos(angle))


@dataclass(frozen=True)
class Pose2D:
    """A planar pose in odom: the robot base or a sensor mount."""

    x: float
    y: float
    yaw: float = 0.0


@dataclass(frozen=True)
class RobotState:
    """Robot pose in odom and its body-frame velocity at time ``t`` (seconds)."""

    t: float
    x: float
    y: float
    yaw: float
    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0

    @property
    def pose(self) -> Pose2D:
        return Pose2D(self.x, self.y, self.yaw)

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y], dtype=float)

    def world_velocity(self) -> tuple[float, float]:
        """Body-frame (vx, vy) rotated into odom."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return c * self.vx - s * self.vy, s * self.vx + c * self.vy


@dataclass(frozen=True)
class VelocityCommand:
    """Body-frame velocity command for an omnidirectional base (m/s, m/s, rad/s)."""

    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0

    @staticmethod
    def zero() -> VelocityCommand:
        return VelocityCommand(0.0, 0.0, 0.0)

    def is_zero(self, eps: float = 1e-9) -> bool:
        return abs(self.vx) <= eps and abs(self.vy) <= eps and abs(self.wz) <= eps


@dataclass(frozen=True)
class Track:
    """A tracked person in odom.

    ``history`` is an (K, 3) array of (t, x, y) rows, oldest first, covering the
    tracker's history window; the reasoners read trajectories from it.
    """

    id: int
    t: float
    x: float
    y: float
    vx: float = 0.0
    vy: float = 0.0
    history: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    confidence: float = 1.0

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y], dtype=float)

    @property
    def velocity(self) -> np.ndarray:
        return np.array([self.vx, self.vy], dtype=float)

    @property
    def speed(self) -> float:
        return math.hypot(self.vx, self.vy)

    @property
    def heading(self) -> float:
        return math.atan2(self.vy, self.vx)


@dataclass(frozen=True)
class Scene:
    """Everything a reasoner needs about one moment: robot, people, obstacles.

    ``obstacles`` is an (K, 2) array of obstacle points in odom (the non-person
    clusters of the LiDAR, or the sim's ground truth in oracle mode).
    """

    t: float
    robot: RobotState
    tracks: tuple[Track, ...]
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    def track(self, track_id: int) -> Track | None:
        for tr in self.tracks:
            if tr.id == track_id:
                return tr
        return None

    @property
    def track_ids(self) -> frozenset[int]:
        return frozenset(tr.id for tr in self.tracks)


@dataclass(frozen=True)
class Group:
    """The believed companion group: a set of track IDs, as of time ``t``."""

    members: frozenset[int]
    t: float

    def __contains__(self, track_id: object) -> bool:
        return track_id in self.members

    def __len__(self) -> int:
        return len(self.members)


@dataclass(frozen=True)
class MembershipChange:
    """A member leaving or a newcomer joining, with the time it was noticed."""

    kind: str  # "left" | "joined"
    ids: frozenset[int]
    t: float


@dataclass(frozen=True)
class Cell:
    """A cell of the interaction space: 1-based (row, col) and its centre in odom."""

    row: int
    col: int
    x: float
    y: float

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y], dtype=float)


@dataclass(frozen=True)
class Goal:
    """Where the controller should drive: a point in odom, a yaw to face, and its source.

    ``vx``/``vy`` (odom, m/s) say how the point moves: a cell of the interaction space moves
    with its group, so the controller tracks where it will be over the horizon, not where it
    was at ``t`` (a fixed point is chased from behind, about a second of walking late).
    """

    x: float
    y: float
    yaw: float | None = None
    t: float = 0.0
    source: str = ""
    vx: float = 0.0
    vy: float = 0.0

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y], dtype=float)
