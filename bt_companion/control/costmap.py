"""Local costmap: an odom-aligned grid around the robot built from obstacle points.

Values follow the Nav2 convention scaled to the paper's 0-100 range: 100 where a cell's
centre is within the robot's radius of an obstacle (the robot's centre there means
contact), then ``99 exp(-k (d - r))`` decaying to 0 at the inflation radius. The paper's
obstacle cost fires where the value is >= tau (50), i.e. within
``r + ln(99/50)/k`` of an obstacle. People are not drawn here: the CBF handles them with
their predicted motion, which a static grid cannot.

The grid is odom-aligned (not robot-aligned) and its origin snapped to the resolution so
consecutive maps agree cell for cell: the rollout indexes it with odom positions directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt

from bt_companion.settings import check_settings, setting

LETHAL = 100


# The inflation radius a robot of radius r gets from the companion skill:
# max(MIN_INFLATION_RADIUS_M, r + INFLATION_MARGIN_M). The decay band beyond r must reach
# past the point where the value drops below the obstacle threshold tau, or the
# threshold would cut at the band's end rather than where the cost says: at the default
# cost_scaling 5/m that point is r + ln(99/tau)/5, 0.14 m beyond r at tau = 50, and the
# 0.3 m margin keeps it inside the band down to tau = 22 (99 exp(-1.5)). The 1 m floor is
# CostmapConfig's default radius, so a small robot keeps the band it was tuned with.
INFLATION_MARGIN_M = 0.3
MIN_INFLATION_RADIUS_M = 1.0


def inflation_radius_for(robot_radius_m: float) -> float:
    """The inflation radius for a robot of ``robot_radius_m`` (see INFLATION_MARGIN_M)."""
    return max(MIN_INFLATION_RADIUS_M, robot_radius_m + INFLATION_MARGIN_M)


@dataclass(frozen=True)
class CostmapConfig:
    """Size and inflation of the local costmap (metres, 1/m)."""

    size_m: float = setting(10.0, "side of the local costmap (m)", minimum=2.0)
    resolution_m: float = setting(0.1, "costmap cell size (m); at most a quarter of the side", minimum=0.01)
    robot_radius_m: float = setting(0.4, "robot radius (m): cells this close to an obstacle are lethal",
                                    minimum=0.05)
    inflation_radius_m: float = setting(1.0, "distance (m) at which the inflated cost reaches 0", above=0.0)
    cost_scaling: float = setting(5.0, "decay rate k (1/m) of the inflated cost 99 exp(-k (d - r))", above=0.0)

    def __post_init__(self) -> None:
        check_settings(self)
        if self.resolution_m > self.size_m / 4:
            raise ValueError(
                f"CostmapConfig.resolution_m ({self.resolution_m:g}) is too coarse for CostmapConfig.size_m "
                f"({self.size_m:g}): at most a quarter of it"
            )
        if self.inflation_radius_m < self.robot_radius_m:
            raise ValueError(
                f"CostmapConfig.inflation_radius_m ({self.inflation_radius_m:g}) must be >= "
                f"CostmapConfig.robot_radius_m ({self.robot_radius_m:g})"
            )


@dataclass(frozen=True)
class LocalCostmap:
    """A (nx, ny) uint8 grid of costs 0-100; cell (i, j) covers [ox + i res, ox + (i+1) res) x ..."""

    origin_x: float
    origin_y: float
    resolution: float
    grid: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        nx, ny = self.grid.shape
        return int(nx), int(ny)

    @classmethod
    def empty(cls, center: tuple[float, float], config: CostmapConfig | None = None) -> LocalCostmap:
        return cls.from_points(np.zeros((0, 2)), center, config)

    @classmethod
    def from_points(
        cls, points: np.ndarray, center: tuple[float, float], config: CostmapConfig | None = None
    ) -> LocalCostmap:
        """Rasterise (K, 2) odom obstacle points around ``center`` and inflate them.

        Points up to the inflation radius outside the window still inflate cells inside
        it (the grid is padded while computing distances), so a wall just beyond the edge
        is not forgotten.
        """
        config = config or CostmapConfig()
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or (pts.size and pts.shape[1] < 2):
            raise ValueError(f"obstacle points must be an (K, 2) array, got shape {pts.shape}")
        pts = pts[:, :2] if pts.size else np.zeros((0, 2))
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        res = config.resolution_m
        n = int(round(config.size_m / res))
        pad = int(math.ceil(config.inflation_radius_m / res)) + 1
        # snap the origin to the resolution so successive maps share cell boundaries
        ox = math.floor((center[0] - config.size_m / 2) / res) * res
        oy = math.floor((center[1] - config.size_m / 2) / res) * res
        m = n + 2 * pad
        occ = np.zeros((m, m), dtype=bool)
        if len(pts):
            ij = np.floor((pts - np.array([ox, oy])) / res).astype(np.int64) + pad
            keep = np.all((ij >= 0) & (ij < m), axis=1)
            ij = ij[keep]
            occ[ij[:, 0], ij[:, 1]] = True
        if not occ.any():
            return cls(ox, oy, res, np.zeros((n, n), dtype=np.uint8))
        dist = distance_transform_edt(~occ) * res
        dist = dist[pad:pad + n, pad:pad + n]
        cost = np.zeros((n, n), dtype=float)
        r = config.robot_radius_m
        band = (dist > r) & (dist <= config.inflation_radius_m)
        cost[band] = 99.0 * np.exp(-config.cost_scaling * (dist[band] - r))
        cost[dist <= r] = LETHAL
        return cls(ox, oy, res, np.clip(np.floor(cost), 0, LETHAL).astype(np.uint8))

    def values_at(self, xy: np.ndarray) -> np.ndarray:
        """Cost at each (N, 2) odom position; 0 outside the window (unknown space is free)."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        ij = np.floor((xy - np.array([self.origin_x, self.origin_y])) / self.resolution).astype(np.int64)
        nx, ny = self.grid.shape
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < nx) & (ij[:, 1] >= 0) & (ij[:, 1] < ny)
        out = np.zeros(len(xy), dtype=np.uint8)
        out[inside] = self.grid[ij[inside, 0], ij[inside, 1]]
        return out

    def blocked(self, xy: np.ndarray, tau: float) -> np.ndarray:
        """Boolean mask: positions where the obstacle cost applies (value >= tau)."""
        return self.values_at(xy) >= tau

    def padded_indicator(self, tau: float) -> np.ndarray:
        """(nx+2, ny+2) float32 grid: 1 where value >= tau, with a zero border.

        The rollout clamps its indices into this padded grid, so every position outside
        the window lands on the zero border: one gather, no masks.
        """
        nx, ny = self.grid.shape
        padded = np.zeros((nx + 2, ny + 2), dtype=np.float32)
        padded[1:-1, 1:-1] = self.grid >= tau
        return padded
