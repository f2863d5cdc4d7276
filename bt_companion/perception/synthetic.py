"""An analytic LiDAR for hand-built test clouds and the perception benchmark.

Rays on an azimuth x elevation grid (the MID-360's -7..+52 degree field of view by
default) are cast against the ground plane, upright cylinders (people: a body and a
head) and axis-aligned boxes (walls), and the nearest hit per ray is returned in the
sensor frame. It is exact geometry, so a test that two people 0.5 m apart give two
detections is about the detector and not about a sampling accident, and it needs no
physics engine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Cylinder:
    """An upright (elliptic) cylinder in the sensor's horizontal frame, z up from the ground.

    ``radius`` is the semi-axis along ``yaw`` and ``radius_y`` (default: the same) the one
    across it, so a body can be an ellipse: shallow chest to back, wide at the shoulders.
    """

    x: float
    y: float
    radius: float
    z0: float
    z1: float
    radius_y: float | None = None
    yaw: float = 0.0


@dataclass(frozen=True)
class Box:
    """An axis-aligned box (min and max corners, z up from the ground)."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]


def person(x: float, y: float, yaw: float = 0.0, shoulder_m: float = 0.42, depth_m: float = 0.26,
           height_m: float = 1.75) -> list[Cylinder]:
    """A person facing ``yaw``: an elliptic body (depth x shoulder width) and a round head on top."""
    head_z = height_m - 0.2
    return [
        Cylinder(x, y, depth_m / 2.0, 0.0, head_z, radius_y=shoulder_m / 2.0, yaw=yaw),
        Cylinder(x, y, 0.09, head_z, height_m),
    ]


def wall(x0: float, y0: float, x1: float, y1: float, height_m: float = 2.5, thick_m: float = 0.2) -> Box:
    """An axis-aligned wall from (x0, y0) to (x1, y1)."""
    lo = (min(x0, x1) - thick_m / 2, min(y0, y1) - thick_m / 2, 0.0)
    hi = (max(x0, x1) + thick_m / 2, max(y0, y1) + thick_m / 2, height_m)
    return Box(lo, hi)


def ray_directions(n_azimuth: int = 500, n_elevation: int = 40, fov_down_deg: float = -7.0,
                   fov_up_deg: float = 52.0, shift: float = 0.0) -> np.ndarray:
    """(n_azimuth * n_elevation, 3) unit ray directions covering the field of view.

    ``shift`` (a fraction of the grid's steps) moves every ray by that share of one azimuth
    and one elevation step: successive scans with shifts 0, 0.618, 0.236, ... fall between
    each other, as the MID-360's non-repeating pattern does (a fixed grid is a spinning
    LiDAR's rings, which the shape evidence's memory of past scans cannot densify).
    """
    frac = shift % 1.0
    az = np.linspace(-math.pi, math.pi, n_azimuth, endpoint=False) + frac * 2 * math.pi / n_azimuth
    step = (fov_up_deg - fov_down_deg) / max(n_elevation - 1, 1)
    el = np.radians(np.clip(np.linspace(fov_down_deg, fov_up_deg, n_elevation) + (frac - 0.5) * step,
                            fov_down_deg, fov_up_deg))
    grid_a, grid_e = np.meshgrid(az, el, indexing="ij")
    a, e = grid_a.ravel(), grid_e.ravel()
    return np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=1)


def cast(
    shapes: list[Cylinder | Box],
    sensor_z_m: float = 0.4,
    directions: np.ndarray | None = None,
    max_range_m: float = 40.0,
    noise_m: float = 0.0,
    seed: int = 0,
    keep_misses: bool = False,
) -> np.ndarray:
    """Points (N, 3) in the sensor frame (sensor at the origin, ``sensor_z_m`` above ground).

    Rays that hit nothing within ``max_range_m`` are dropped, or returned as NaN rows with
    ``keep_misses`` (as drivers that keep a fixed cloud layout do). ``noise_m`` adds
    Gaussian range noise.
    """
    d = ray_directions() if directions is None else np.asarray(directions, dtype=float)
    origin = np.array([0.0, 0.0, sensor_z_m])
    best = np.full(d.shape[0], np.inf)
    down = d[:, 2] < -1e-9
    best[down] = -sensor_z_m / d[down, 2]  # ground plane z = 0
    for s in shapes:
        if isinstance(s, Cylinder):
            # In the cylinder's frame scaled to a unit circle; the ray parameter t is unchanged.
            cy_, sy_ = math.cos(s.yaw), math.sin(s.yaw)
            ry = s.radius if s.radius_y is None else s.radius_y
            ox = (cy_ * -s.x + sy_ * -s.y) / s.radius
            oy = (-sy_ * -s.x + cy_ * -s.y) / ry
            ux = (cy_ * d[:, 0] + sy_ * d[:, 1]) / s.radius
            uy = (-sy_ * d[:, 0] + cy_ * d[:, 1]) / ry
            aa = ux * ux + uy * uy
            b = ux * ox + uy * oy
            c = ox * ox + oy * oy - 1.0
            disc = b * b - aa * c
            ok = (disc >= 0) & (aa > 1e-12)
            t = np.full(d.shape[0], np.inf)
            t[ok] = (-b[ok] - np.sqrt(disc[ok])) / aa[ok]
            with np.errstate(invalid="ignore"):  # inf * 0 for horizontal rays that miss
                z = origin[2] + t * d[:, 2]
            hit = ok & (t > 0) & (z >= s.z0) & (z <= s.z1)
            best = np.where(hit & (t < best), t, best)
        else:
            lo = np.asarray(s.lo) - origin
            hi = np.asarray(s.hi) - origin
            with np.errstate(divide="ignore", invalid="ignore"):
                inv = 1.0 / d
                t1, t2 = lo * inv, hi * inv
            tmin = np.nanmax(np.minimum(t1, t2), axis=1)
            tmax = np.nanmin(np.maximum(t1, t2), axis=1)
            hit = (tmax >= tmin) & (tmin > 0)
            best = np.where(hit & (tmin < best), tmin, best)
    if noise_m > 0:
        rng = np.random.default_rng(seed)
        best = best + rng.normal(0.0, noise_m, best.shape)
    valid = np.isfinite(best) & (best > 0) & (best <= max_range_m)
    pts = d * np.where(valid, best, 0.0)[:, None]
    if keep_misses:
        pts[~valid] = np.nan
        return pts.astype(np.float32)
    return pts[valid].astype(np.float32)


__all__ = ["Box", "Cylinder", "cast", "person", "ray_directions", "wall"]
