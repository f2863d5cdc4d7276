"""The group interaction space Q of the paper (eq. 2-5): a grid of candidate robot positions.

    q_{n,m} = [x_min(G) + (n-1)Δ - x_off,  y_min(G) + (m-1)Δ - y_off]          (eq. 3)
    N = (x_max - x_min + 2 x_off)/Δ + 1,   M = (y_max - y_min + 2 y_off)/Δ + 1   (eq. 4, 5)

n = 1..N are the columns (along x), m = 1..M the rows (along y); cells are addressed as
1-based ``(row, col)`` = ``(m, n)`` like :class:`bt_companion.model.Cell`.

Why a heading frame: the paper takes x and y in the global frame, so "the column in front of
the group" depends on where the group happens to walk. By default we take x along the
group's mean velocity and y to its left (REP 103), so column N is always ahead of the group,
column 1 behind it, row 1 on its right and row M on its left, in every picture and every
prompt. A group standing still has no heading; it then falls back to the global frame
(or to a heading the caller passes, e.g. a smoothed one). ``frame="global"`` gives the
paper's exact form. The grid's origin is the group centroid; eq. 3 is translation
invariant, so in the global frame the cells are exactly the paper's.

When the extent plus the offsets is not a whole number of spacings, N and M are rounded up
and the grid is centred on the group's bounding box (the spare fraction of a spacing is split
between both ends), so it still covers ``[x_min - x_off, x_max + x_off]`` and both sides of
the group get the same cells. When the count is whole, as the paper assumes, this is eq. 3
exactly. ``x_min``/``y_min`` of the space are the shifted starts used in eq. 3.

Each cell carries its centre in odom, its distance to the nearest member, to the nearest
person of any kind and to the nearest obstacle point, ``blocked`` (an obstacle lies across the
straight line from the group's centroid to the cell: the cell is behind a wall or a pillar,
out of the group's reach) and ``unsafe``: blocked, or closer than the clearances to a person
or an obstacle (the robot could not stand there without entering someone's space or
touching something). ``occupied`` marks cells a person stands in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from bt_companion.model import STANDING_SPEED_MPS, Cell, Group, Scene, wrap_angle
from bt_companion.settings import check_settings, setting

FRAMES = ("heading", "global")


@dataclass(frozen=True)
class SpaceParams:
    """Grid geometry and safety clearances. Defaults: the paper's Δ = 0.5 m, offsets 1.5 m.

    ``person_clearance_m`` defaults to the paper's CBF radius r = 1.0 m: a goal closer to a
    person than that is one the controller may never reach. ``obstacle_clearance_m`` is the
    robot's footprint radius plus a margin. A cell is ``blocked`` when an obstacle point lies
    within ``line_of_sight_m`` of the segment from the group centroid to it.
    ``still_speed_mps``: below this mean speed the group has no heading and the global frame
    is used. Obstacle distances are exact up to ``obstacle_range_m``; beyond it they may
    read larger (or inf), which no rule here distinguishes from "far".
    """

    delta_m: float = setting(0.5, "grid spacing Δ (paper: 0.5 m)", minimum=0.05)
    x_offset_m: float = setting(1.5, "x offset of the grid (paper: 1.5 m)", minimum=0.0)
    y_offset_m: float = setting(1.5, "y offset of the grid (paper: 1.5 m)", minimum=0.0)
    frame: str = setting("heading", "'heading' (x along the group's walk) or 'global' (the paper's exact form)",
                         choices=FRAMES)
    still_speed_mps: float = setting(STANDING_SPEED_MPS, "below this mean speed the group has no heading of its own",
                                     minimum=0.0)
    person_clearance_m: float = setting(1.0, "cells closer than this to a person are unsafe (CBF r)", minimum=0.0)
    obstacle_clearance_m: float = setting(0.6, "cells closer than this to an obstacle point are unsafe",
                                          minimum=0.0)
    occupied_radius_m: float = setting(0.3, "a cell whose centre is this close to a person is occupied",
                                       minimum=0.0)
    line_of_sight_m: float = setting(0.25, "an obstacle this close to the centroid-cell segment blocks the cell",
                                     minimum=0.0)
    obstacle_range_m: float = setting(5.0, "obstacle distances are exact up to this range", above=0.0)

    def __post_init__(self) -> None:
        check_settings(self)


class HeadingFilter:
    """A low-pass filter on the group's heading, so the grid does not twitch with every step.

    Exponential on the unit circle with time constant ``tau_s`` (0: no filtering); while the
    group stands still (no heading) the last one is kept, and before it has ever walked the
    value is None (the global frame).
    """

    def __init__(self, tau_s: float) -> None:
        self.tau_s = tau_s
        self.heading: float | None = None
        self._t: float | None = None

    def update(self, raw: float | None, now: float) -> float | None:
        if raw is None:
            return self.heading
        if self.heading is None or self._t is None or self.tau_s <= 0:
            self.heading = raw
        else:
            a = 1.0 - math.exp(-max(0.0, now - self._t) / self.tau_s)
            self.heading = wrap_angle(self.heading + a * wrap_angle(raw - self.heading))
        self._t = now
        return self.heading


def grid_size(extent_m: float, offset_m: float, delta_m: float) -> int:
    """Eq. 4/5: ``(extent + 2 offset)/Δ + 1``, rounded up to a whole number of cells."""
    return math.ceil((extent_m + 2.0 * offset_m) / delta_m - 1e-9) + 1


@dataclass(frozen=True)
class InteractionSpace:
    """The grid Q for one group at one moment, with per-cell safety data.

    Per-cell arrays are (M, N), indexed ``[row - 1, col - 1]``; ``centres`` is (M, N, 2) in
    odom. ``origin``/``yaw`` define the grid frame: local = R(-yaw) (odom - origin).
    ``x_min``/``y_min`` (``x_max``/``y_max``) are the members' minima (maxima) in that frame,
    moved out by half the rounding spare so the grid is centred (eq. 3 uses them).
    """

    t: float
    members: frozenset[int]
    frame: str
    origin: tuple[float, float]
    yaw: float
    x_min: float
    y_min: float
    x_max: float
    y_max: float
    params: SpaceParams
    centres: np.ndarray
    member_distance: np.ndarray
    person_distance: np.ndarray
    obstacle_distance: np.ndarray
    occupied: np.ndarray
    blocked: np.ndarray
    unsafe: np.ndarray
    velocity: tuple[float, float] = (0.0, 0.0)  # the members' mean velocity (odom); zero when it stands

    @property
    def n_cols(self) -> int:
        """N, the number of columns (along the frame's x)."""
        return int(self.centres.shape[1])

    @property
    def n_rows(self) -> int:
        """M, the number of rows (along the frame's y)."""
        return int(self.centres.shape[0])

    @classmethod
    def build(
        cls,
        scene: Scene,
        group: Group | frozenset[int],
        params: SpaceParams | None = None,
        heading: float | None = None,
    ) -> InteractionSpace:
        """Same as :func:`build_space`."""
        return build_space(scene, group, params, heading)

    # --- geometry -------------------------------------------------------------------
    def to_local(self, xy: np.ndarray) -> np.ndarray:
        """Odom points (..., 2) into the grid frame (x along the group's heading)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        d = np.asarray(xy, dtype=float) - np.asarray(self.origin)
        return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)

    def to_odom(self, local: np.ndarray) -> np.ndarray:
        """Grid-frame points (..., 2) into odom."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        q = np.asarray(local, dtype=float)
        return np.stack(
            [self.origin[0] + c * q[..., 0] - s * q[..., 1], self.origin[1] + s * q[..., 0] + c * q[..., 1]],
            axis=-1,
        )

    def local_of_cell(self, row: int, col: int) -> tuple[float, float]:
        """Eq. 3 for cell (m=row, n=col) in the grid frame."""
        p = self.params
        return (
            self.x_min + (col - 1) * p.delta_m - p.x_offset_m,
            self.y_min + (row - 1) * p.delta_m - p.y_offset_m,
        )

    def contains(self, row: int, col: int) -> bool:
        return 1 <= row <= self.n_rows and 1 <= col <= self.n_cols

    def cell(self, row: int, col: int) -> Cell:
        """The cell (row, col) with its centre in odom; ValueError outside the grid."""
        if not self.contains(row, col):
            raise ValueError(f"cell (row {row}, col {col}) outside the {self.n_rows}x{self.n_cols} grid")
        x, y = self.centres[row - 1, col - 1]
        return Cell(row=row, col=col, x=float(x), y=float(y))

    def index_of(self, xy: np.ndarray | tuple[float, float]) -> tuple[int, int] | None:
        """(row, col) of the cell nearest an odom point, or None if it lies outside the grid."""
        u, v = self.to_local(np.asarray(xy, dtype=float))
        p = self.params
        col = int(np.rint((u - (self.x_min - p.x_offset_m)) / p.delta_m)) + 1
        row = int(np.rint((v - (self.y_min - p.y_offset_m)) / p.delta_m)) + 1
        return (row, col) if self.contains(row, col) else None

    def is_safe(self, row: int, col: int) -> bool:
        return self.contains(row, col) and not bool(self.unsafe[row - 1, col - 1])

    def safe_cells(self) -> list[Cell]:
        rows, cols = np.nonzero(~self.unsafe)
        return [self.cell(int(r) + 1, int(c) + 1) for r, c in zip(rows, cols, strict=True)]

    @property
    def heading(self) -> float | None:
        """The frame's yaw if it follows the group's heading, else None (global frame)."""
        return self.yaw if self.frame == "heading" else None


def group_heading(scene: Scene, members: frozenset[int], still_speed_mps: float) -> float | None:
    """Direction of the members' mean velocity, or None when they (on average) stand still."""
    vs = [tr.velocity for tr in scene.tracks if tr.id in members]
    if not vs:
        return None
    v = np.mean(vs, axis=0)
    if float(np.hypot(*v)) < still_speed_mps:
        return None
    return float(math.atan2(v[1], v[0]))


def _nearest(points: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """(M, N) distance from each centre to the nearest of ``points`` (K, 2); inf if none.

    A k-d tree, because the obstacle layer of a corridor holds thousands of points and a
    brute-force (cells x points) table costs several milliseconds per tick.
    """
    if len(points) == 0:
        return np.full(centres.shape[:2], np.inf)
    flat = centres.reshape(-1, 2)
    if len(points) <= 64:
        d = np.linalg.norm(flat[:, None, :] - points[None, :, :], axis=2).min(axis=1)
    else:
        d, _ = cKDTree(points).query(flat, k=1)
    return np.asarray(d, dtype=float).reshape(centres.shape[:2])


def _blocked(centres: np.ndarray, origin: np.ndarray, points: np.ndarray, radius: float) -> np.ndarray:
    """(M, N) True where an obstacle point lies within ``radius`` of the segment origin -> centre."""
    out = np.zeros(centres.shape[:2], dtype=bool)
    if len(points) == 0 or radius <= 0:
        return out
    flat = centres.reshape(-1, 2)
    lo = np.minimum(flat.min(axis=0), origin) - radius
    hi = np.maximum(flat.max(axis=0), origin) + radius
    pts = points[np.all((points >= lo) & (points <= hi), axis=1)]
    if len(pts) == 0:
        return out
    # by components, (C, P) each: sums over a trailing axis of length 2 cost several times more
    abx, aby = (flat[:, 0] - origin[0])[:, None], (flat[:, 1] - origin[1])[:, None]  # (C, 1)
    ab2 = np.maximum(abx * abx + aby * aby, 1e-12)
    hit = np.zeros(len(flat), dtype=bool)
    for k in range(0, len(pts), 1024):
        apx, apy = pts[None, k : k + 1024, 0] - origin[0], pts[None, k : k + 1024, 1] - origin[1]  # (1, P)
        t = np.clip((apx * abx + apy * aby) / ab2, 0.0, 1.0)  # (C, P)
        ex, ey = apx - t * abx, apy - t * aby
        hit |= (ex * ex + ey * ey < radius * radius).any(axis=1)
    return hit.reshape(centres.shape[:2])


def build_space(
    scene: Scene,
    group: Group | frozenset[int],
    params: SpaceParams | None = None,
    heading: float | None = None,
) -> InteractionSpace:
    """Build Q around the live members of ``group`` in ``scene``.

    ``heading`` overrides the group's own heading in the heading frame (the skill passes a
    smoothed one so the grid does not jitter); it is ignored with ``frame="global"``.
    Raises ValueError if no member of the group is among the scene's tracks.
    """
    params = params or SpaceParams()
    members = frozenset(group.members if isinstance(group, Group) else group)
    pts = np.array([tr.position for tr in scene.tracks if tr.id in members], dtype=float).reshape(-1, 2)
    if len(pts) == 0:
        raise ValueError("no member of the group is visible: cannot build the interaction space")
    origin = pts.mean(axis=0)
    vel = np.array([tr.velocity for tr in scene.tracks if tr.id in members], dtype=float).reshape(-1, 2).mean(axis=0)
    if not np.all(np.isfinite(vel)) or float(np.hypot(*vel)) < params.still_speed_mps:
        vel = np.zeros(2)  # a group standing still: its cells stay put (velocity is only noise then)
    if params.frame == "heading":
        yaw = heading if heading is not None else group_heading(scene, members, params.still_speed_mps)
        frame = "heading" if yaw is not None else "global"
        yaw = 0.0 if yaw is None else float(yaw)
    else:
        frame, yaw = "global", 0.0
    c, s = math.cos(yaw), math.sin(yaw)
    d = pts - origin
    local = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])
    lo = local.min(axis=0)
    hi = local.max(axis=0)
    n = grid_size(hi[0] - lo[0], params.x_offset_m, params.delta_m)
    m = grid_size(hi[1] - lo[1], params.y_offset_m, params.delta_m)
    # Centre a rounded-up grid on the bounding box (no shift when the count is whole).
    spare_x = (n - 1) * params.delta_m - (hi[0] - lo[0] + 2 * params.x_offset_m)
    spare_y = (m - 1) * params.delta_m - (hi[1] - lo[1] + 2 * params.y_offset_m)
    x_min, y_min = lo[0] - spare_x / 2, lo[1] - spare_y / 2
    x_max, y_max = hi[0] + spare_x / 2, hi[1] + spare_y / 2
    us = x_min + np.arange(n) * params.delta_m - params.x_offset_m
    vs = y_min + np.arange(m) * params.delta_m - params.y_offset_m
    uu, vv = np.meshgrid(us, vs)  # (M, N): rows vary along y, columns along x
    centres = np.stack([origin[0] + c * uu - s * vv, origin[1] + s * uu + c * vv], axis=-1)
    everyone = np.array([tr.position for tr in scene.tracks], dtype=float).reshape(-1, 2)
    obstacles = np.asarray(scene.obstacles, dtype=float).reshape(-1, 2)
    member_d = _nearest(pts, centres)
    person_d = _nearest(everyone, centres)
    # Only points near the grid can be anyone's nearest within obstacle_range_m: crop first.
    lo_xy = centres.reshape(-1, 2).min(axis=0) - params.obstacle_range_m
    hi_xy = centres.reshape(-1, 2).max(axis=0) + params.obstacle_range_m
    near = obstacles[np.all((obstacles >= lo_xy) & (obstacles <= hi_xy), axis=1)]
    obstacle_d = _nearest(near, centres)
    blocked = _blocked(centres, origin, obstacles, params.line_of_sight_m)
    unsafe = (person_d < params.person_clearance_m) | (obstacle_d < params.obstacle_clearance_m) | blocked
    return InteractionSpace(
        t=scene.t,
        members=members,
        frame=frame,
        origin=(float(origin[0]), float(origin[1])),
        yaw=yaw,
        x_min=float(x_min),
        y_min=float(y_min),
        x_max=float(x_max),
        y_max=float(y_max),
        params=params,
        centres=centres,
        member_distance=member_d,
        person_distance=person_d,
        obstacle_distance=obstacle_d,
        occupied=person_d < params.occupied_radius_m,
        blocked=blocked,
        unsafe=unsafe,
        velocity=(float(vel[0]), float(vel[1])),
    )
