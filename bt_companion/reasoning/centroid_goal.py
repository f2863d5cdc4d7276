"""Where to walk without the interaction space: a point on a circle around the group's centroid.

The ablation "without the interaction space" (Vu & Liu, Table III) takes the grid of cells
(paper eq. 2-5) and every rule that comes with it (unsafe and blocked cells, the reasoner's
or the geometric cell choice, the fixed cell) out of the companion. What is left is the
plainest free choice of position that still keeps company: the point at a comfortable
distance from the group's centroid, on the line from the centroid to the robot, i.e. the
point of that circle nearest to where the robot already is.

The radius is ``gap_m`` past the farthest member: ``max_i |p_i - c| + gap_m``. Why not a
fixed radius from the centroid: a fixed radius lies inside a large group (the group-size
scenarios have 12 members), so the goal would be among the members; with the gap past the
farthest member the circle clears every member by at least ``gap_m`` along the radius. The
default gap, 1.0 m, is the CBF radius r (paper) and the geometric reasoner's lateral gap.

What the choice knows nothing of, by design: obstacles (the goal may be in a wall), which
side of the group is socially right, and the group's path (the goal may be in front of the
group, where it walks). Nothing smooths the goal either; it moves with the centroid and the
robot.

Core: imports neither py_trees nor ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bt_companion.model import STANDING_SPEED_MPS, Goal, Scene
from bt_companion.settings import check_settings, setting

SOURCE = "centroid_radius"
# The robot closer than this to the centroid has no direction to it: the group's right is used.
COINCIDENT_M = 1e-6


@dataclass(frozen=True)
class CentroidGoalConfig:
    """The circle around the centroid on which the robot walks."""

    gap_m: float = setting(1.0, "radius past the farthest member from the centroid (m); default = the CBF r",
                           above=0.0)
    still_speed_mps: float = setting(STANDING_SPEED_MPS, "below this mean member speed the group has no heading "
                                                         "(the goal then has no yaw)", minimum=0.0)

    def __post_init__(self) -> None:
        check_settings(self)


def centroid_radius_goal(scene: Scene, members: frozenset[int], config: CentroidGoalConfig | None = None) -> Goal:
    """The point ``radius`` from the members' centroid nearest the robot, facing the group's walk.

    ``radius`` is the farthest live member's distance from the centroid plus ``gap_m``. When the
    robot stands on the centroid, the point on the group's right (REP 103: heading - 90 deg;
    -y in odom for a standing group) is taken. The goal's yaw is the members' mean walking
    direction, None while they stand still. Raises ValueError when no member is a track of
    ``scene``.
    """
    cfg = config or CentroidGoalConfig()
    tracks = [tr for tr in scene.tracks if tr.id in members]
    if not tracks:
        raise ValueError(f"no member of {sorted(members)} is tracked: no centroid to walk around")
    pts = np.array([tr.position for tr in tracks], dtype=float)
    if not np.all(np.isfinite(pts)):
        raise ValueError("a member's position is not finite")
    centre = pts.mean(axis=0)
    radius = float(np.max(np.linalg.norm(pts - centre, axis=1))) + cfg.gap_m
    v = np.mean([tr.velocity for tr in tracks], axis=0)
    yaw = float(math.atan2(v[1], v[0])) if float(np.hypot(*v)) >= max(cfg.still_speed_mps, 1e-12) else None
    away = np.array([scene.robot.x, scene.robot.y], dtype=float) - centre
    norm = float(np.hypot(*away))
    if norm > COINCIDENT_M:
        direction = away / norm
    else:
        right = (yaw if yaw is not None else 0.0) - math.pi / 2
        direction = np.array([math.cos(right), math.sin(right)])
    x, y = centre + radius * direction
    vx, vy = (float(v[0]), float(v[1])) if yaw is not None and bool(np.all(np.isfinite(v))) else (0.0, 0.0)
    return Goal(x=float(x), y=float(y), yaw=yaw, t=scene.t, source=SOURCE, vx=vx, vy=vy)  # moves with the group


__all__ = ["SOURCE", "CentroidGoalConfig", "centroid_radius_goal"]
