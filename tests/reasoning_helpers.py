"""Scenes and a minimal grid for the VLM, parsing, worker and renderer tests.

``SimpleGrid`` implements only what parsing and rendering ask of an interaction space
(shape, cell centres, safety), on a grid turned by ``yaw``, so those modules are tested
apart from ``bt_companion.space``; the skills' tests use the real space.
"""

from __future__ import annotations

import math

import numpy as np

from bt_companion.model import Cell, RobotState, Scene, Track


def walking_track(track_id: int, x: float, y: float, vx: float, vy: float, t: float = 10.0,
                  history_s: float = 4.0) -> Track:
    """A person at (x, y) at time t who has walked at constant velocity for ``history_s``."""
    ts = np.arange(t - history_s, t + 1e-9, 0.2)
    hist = np.column_stack([ts, x - vx * (t - ts), y - vy * (t - ts)])
    return Track(id=track_id, t=t, x=x, y=y, vx=vx, vy=vy, history=hist)


def group_scene(t: float = 10.0) -> Scene:
    """Three members walking +x beside the robot, a passer-by walking -x, one crossing, a wall."""
    tracks = (
        walking_track(1, 10.0, 0.0, 1.1, 0.0, t),
        walking_track(2, 10.2, 0.8, 1.1, 0.0, t),
        walking_track(3, 9.5, 0.4, 1.1, 0.05, t),
        walking_track(9, 14.0, 5.0, -1.0, 0.0, t),
        walking_track(12, 16.0, -4.0, 0.0, 0.9, t),
    )
    wall = np.array([[x, -2.6] for x in np.arange(8.0, 18.0, 0.1)])
    robot = RobotState(t=t, x=9.8, y=-1.3, yaw=0.0, vx=1.1)
    return Scene(t=t, robot=robot, tracks=tracks, obstacles=wall)


class SimpleGrid:
    """An N x M grid of 0.5 m cells; cell (r, c) centre = origin + R(yaw) @ ((c-1) d, (r-1) d)."""

    def __init__(self, n_cols: int = 9, n_rows: int = 8, origin: tuple[float, float] = (8.0, -2.0),
                 yaw: float = 0.0, spacing: float = 0.5, unsafe: set[tuple[int, int]] | None = None) -> None:
        self._n, self._m = n_cols, n_rows
        self.origin = np.asarray(origin, dtype=float)
        self.yaw = yaw
        self.spacing = spacing
        self.unsafe = set(unsafe or ())

    @property
    def n_cols(self) -> int:
        return self._n

    @property
    def n_rows(self) -> int:
        return self._m

    def cell(self, row: int, col: int) -> Cell:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        lx, ly = (col - 1) * self.spacing, (row - 1) * self.spacing
        return Cell(row, col, float(self.origin[0] + c * lx - s * ly), float(self.origin[1] + s * lx + c * ly))

    def is_safe(self, row: int, col: int) -> bool:
        return (row, col) not in self.unsafe
