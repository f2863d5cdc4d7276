"""The shape statistics of every piece of a scan at once, by segment reductions.

Why: a scan has 10-30 person-sized pieces, and the classical gates ask the same dozen
questions of each (count, top, bottom, nearest range, principal axis, thickness, width,
the upper half's width, whether the top is in view, the width across the ray). Asked one
piece at a time that is some 40 small numpy calls a piece, and their overhead, not the
arithmetic, was a millisecond of a 20k-point scan. Here the pieces' points are laid end to
end once and each question is one ``ufunc.reduceat`` over all of them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PieceStats:
    """Per-piece statistics (K pieces); distances in metres, heights above ground.

    ``axis`` is the principal axis of the piece's footprint and ``minor`` the standard
    deviation across it; ``width`` the extent along the axis and ``upper_width`` that of
    the points in the upper half of the piece (``upper_count`` of them); ``top_in_view``
    whether every return lies under the field of view's top (less the margin) at its own
    range; ``half_across`` half the extent across the sensor ray through ``mean``.
    """

    count: np.ndarray
    top: np.ndarray
    bottom: np.ndarray
    near: np.ndarray
    mean: np.ndarray
    minor: np.ndarray
    axis: np.ndarray
    width: np.ndarray
    upper_width: np.ndarray
    upper_count: np.ndarray
    top_in_view: np.ndarray
    half_across: np.ndarray


def piece_stats(points: np.ndarray, pieces: Sequence[np.ndarray], sensor_xy: np.ndarray, sensor_z_m: float,
                fov_up_deg: float, top_margin_m: float) -> PieceStats:
    """Statistics of each non-empty piece (index arrays into ``points``, (N, >=3))."""
    counts = np.array([p.shape[0] for p in pieces], dtype=np.int64)
    if counts.size == 0 or counts.min() == 0:
        raise ValueError("piece_stats needs at least one piece and no empty piece")
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    owner = np.repeat(np.arange(counts.size), counts)
    cat = points.take(np.concatenate(pieces), axis=0)  # take: several times a fancy row index
    x, y, z = cat[:, 0], cat[:, 1], cat[:, 2]
    top = np.maximum.reduceat(z, starts)
    bottom = np.minimum.reduceat(z, starts)
    rx, ry = x - sensor_xy[0], y - sensor_xy[1]
    r2 = rx * rx + ry * ry
    near = np.sqrt(np.minimum.reduceat(r2, starts))
    n = counts.astype(np.float64)
    mean = np.stack([np.add.reduceat(x, starts) / n, np.add.reduceat(y, starts) / n], axis=1)
    dx, dy = x - mean[owner, 0], y - mean[owner, 1]
    dof = np.maximum(n - 1.0, 1.0)
    sxx, syy = np.add.reduceat(dx * dx, starts) / dof, np.add.reduceat(dy * dy, starts) / dof
    sxy = np.add.reduceat(dx * dy, starts) / dof
    half_tr, det = 0.5 * (sxx + syy), sxx * syy - sxy * sxy
    root = np.sqrt(np.maximum(half_tr * half_tr - det, 0.0))
    minor = np.sqrt(np.maximum(half_tr - root, 0.0))
    angle = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    axis = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    along = dx * axis[owner, 0] + dy * axis[owner, 1]
    width = np.maximum.reduceat(along, starts) - np.minimum.reduceat(along, starts)
    upper = z >= 0.5 * top[owner]
    upper_count = np.add.reduceat(upper.astype(np.int64), starts)
    upper_width = (np.maximum.reduceat(np.where(upper, along, -np.inf), starts)
                   - np.minimum.reduceat(np.where(upper, along, np.inf), starts))
    edge = sensor_z_m + np.sqrt(r2) * math.tan(math.radians(fov_up_deg)) - top_margin_m
    in_view = np.minimum.reduceat((z < edge).astype(np.int8), starts).astype(bool)
    ray = mean - sensor_xy
    dist = np.maximum(np.hypot(ray[:, 0], ray[:, 1]), 1e-12)
    ux, uy = ray[:, 0] / dist, ray[:, 1] / dist
    across = -dx * uy[owner] + dy * ux[owner]
    half_across = 0.5 * (np.maximum.reduceat(across, starts) - np.minimum.reduceat(across, starts))
    return PieceStats(count=counts, top=top, bottom=bottom, near=near, mean=mean, minor=minor, axis=axis,
                      width=width, upper_width=upper_width, upper_count=upper_count, top_in_view=in_view,
                      half_across=half_across)


__all__ = ["PieceStats", "piece_stats"]
