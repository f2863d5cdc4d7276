"""Wall fragments: person-sized pieces that lie on a straight run of other occupied cells.

A wall seen between people, or far away where the beams are sparse, falls apart into
person-sized pieces, as tall as a person and as wide. Such a piece is told apart by lying
on the straight run of occupied cells beside it (the rest of the wall); a person standing
at a wall stands at least a body's depth in front of that line, and a row of people side
by side is not straight: bodies are deep, so their cells form a band.

Why the grid and why all pieces at once: a window of the occupancy grid around a piece is
a slice, where a k-d tree of every return costs milliseconds to build; and a scan of a
street with walls has 10-40 pieces to test, whose windows are gathered in one array (the
offsets of the largest window, masked per piece) so that every step is one numpy call for
all of them rather than some 30 calls a piece.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

# the piece itself must be this flat (standard deviation across its footprint, m)
MAX_RESIDUAL_M = 0.03
# and lie this close, on average, to the line its neighbourhood's cells run along (m)
MAX_OFFSET_M = 0.06
# the support is looked for within this radius, or a tenth of the range where beams are sparser
MIN_RADIUS_M = 0.8
RADIUS_PER_RANGE = 0.1


def _segment_sums(values: np.ndarray, owner: np.ndarray, k: int) -> np.ndarray:
    return np.bincount(owner, weights=values, minlength=k)


def _principal(sxx: np.ndarray, syy: np.ndarray, sxy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smaller eigenvalue, and the major and minor unit axes, of 2x2 covariances (closed form)."""
    half_tr, det = 0.5 * (sxx + syy), sxx * syy - sxy * sxy
    small = half_tr - np.sqrt(np.maximum(half_tr * half_tr - det, 0.0))
    angle = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    major = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    return small, major, np.stack([-major[:, 1], major[:, 0]], axis=1)


class LineSupport:
    """The scan's occupancy grid (cell ``(i, j)`` spans ``(origin + (i, j)) * cell_m`` in odom)."""

    def __init__(self, occupied: np.ndarray, origin: np.ndarray, cell_m: float) -> None:
        self.occupied = occupied
        self.origin = origin
        self.cell_m = cell_m

    def continues_line(self, piece_xy: np.ndarray, piece_cells: np.ndarray, sensor_xy: np.ndarray,
                       min_length_m: float) -> bool:
        """Whether one piece (points (N, 2), and their grid cells (N, 2)) is a wall fragment."""
        return bool(self.continue_lines([piece_xy], [piece_cells], sensor_xy, min_length_m)[0])

    def continue_lines(self, pieces_xy: Sequence[np.ndarray], pieces_cells: Sequence[np.ndarray],
                       sensor_xy: np.ndarray, min_length_m: float) -> np.ndarray:
        """For each piece, whether it lies on a straight run of other occupied cells ``min_length_m`` long.

        A piece is a wall fragment when it is flat itself, when at least four other occupied
        cells lie within the search radius of its centroid, when those cells run along a
        straight line (they scatter by at most 0.03 m plus 0.3 of a cell about it), when the
        piece lies on that line, and when line and piece together span ``min_length_m``.
        """
        k_all = len(pieces_xy)
        out = np.zeros(k_all, dtype=bool)
        if k_all == 0:
            return out
        sizes = np.array([p.shape[0] for p in pieces_xy], dtype=np.int64)
        if sizes.min() == 0:
            raise ValueError("continue_lines needs no empty piece")
        owner = np.repeat(np.arange(k_all), sizes)
        xy = np.concatenate(pieces_xy)
        n = sizes.astype(np.float64)
        mean_p = np.stack([_segment_sums(xy[:, 0], owner, k_all), _segment_sums(xy[:, 1], owner, k_all)], axis=1)
        mean_p /= n[:, None]
        dx, dy = xy[:, 0] - mean_p[owner, 0], xy[:, 1] - mean_p[owner, 1]
        dof = np.maximum(n - 1.0, 1.0)
        small_p, _, _ = _principal(_segment_sums(dx * dx, owner, k_all) / dof,
                                   _segment_sums(dy * dy, owner, k_all) / dof,
                                   _segment_sums(dx * dy, owner, k_all) / dof)
        flat = np.flatnonzero(np.sqrt(np.maximum(small_p, 0.0)) <= MAX_RESIDUAL_M)  # curved: a body, not a stretch
        if flat.size == 0:
            return out
        cell = self.cell_m
        mean_f = mean_p[flat]
        # far away the beams are sparse: look wider for support
        radius = np.maximum(MIN_RADIUS_M, RADIUS_PER_RANGE * np.hypot(mean_f[:, 0] - sensor_xy[0],
                                                                       mean_f[:, 1] - sensor_xy[1]))
        centre = np.floor(mean_f / cell).astype(np.int64) - self.origin
        reach = np.ceil(radius / cell).astype(np.int64)
        big = int(reach.max())
        di, dj = (a.ravel() for a in np.meshgrid(np.arange(-big, big + 1), np.arange(-big, big + 1), indexing="ij"))
        wi, wj = centre[:, :1] + di[None, :], centre[:, 1:] + dj[None, :]  # (F, M) window cells
        shape = self.occupied.shape
        inside = ((np.abs(di)[None, :] <= reach[:, None]) & (np.abs(dj)[None, :] <= reach[:, None])
                  & (wi >= 0) & (wj >= 0) & (wi < shape[0]) & (wj < shape[1]))
        occ = np.zeros(wi.shape, dtype=bool)
        occ[inside] = self.occupied[wi[inside], wj[inside]]
        # the piece's own cells are not support
        stride = shape[0] * shape[1]
        flat_cells = [pieces_cells[f] for f in flat.tolist()]
        row = np.repeat(np.arange(flat.size), [c.shape[0] for c in flat_cells])
        own_cells = np.concatenate(flat_cells)
        own = np.unique(row * stride + own_cells[:, 0] * shape[1] + own_cells[:, 1])
        rows = np.broadcast_to(np.arange(flat.size)[:, None], wi.shape)
        hits = np.flatnonzero(occ.ravel())
        is_own = np.isin(rows.ravel()[hits] * stride + wi.ravel()[hits] * shape[1] + wj.ravel()[hits], own)
        support = occ.ravel().copy()
        support[hits[is_own]] = False
        support = support.reshape(wi.shape)
        enough = support.sum(axis=1) >= 4
        lx = (wi + self.origin[0] + 0.5) * cell
        ly = (wj + self.origin[1] + 0.5) * cell
        support &= np.hypot(lx - mean_f[:, :1], ly - mean_f[:, 1:]) <= radius[:, None]
        count = support.sum(axis=1)
        enough &= count >= 4
        if not enough.any():
            return out
        f_rows = np.flatnonzero(enough)
        support, lx, ly, count = support[f_rows], lx[f_rows], ly[f_rows], count[f_rows].astype(np.float64)
        pieces = flat[f_rows]
        sel_row, sel_col = np.nonzero(support)
        px, py = lx[sel_row, sel_col], ly[sel_row, sel_col]
        k = f_rows.size
        mx, my = _segment_sums(px, sel_row, k) / count, _segment_sums(py, sel_row, k) / count
        ex, ey = px - mx[sel_row], py - my[sel_row]
        small, major, normal = _principal(_segment_sums(ex * ex, sel_row, k) / (count - 1.0),
                                          _segment_sums(ey * ey, sel_row, k) / (count - 1.0),
                                          _segment_sums(ex * ey, sel_row, k) / (count - 1.0))
        # cell centres of a straight wall scatter by up to half a cell about its line
        straight = np.sqrt(np.maximum(small, 0.0)) <= 0.03 + 0.3 * cell  # else a corner, people, poles
        # the piece's points, each against its piece's line
        slot = np.full(k_all, -1, dtype=np.int64)
        slot[pieces] = np.arange(k)
        mine = slot[owner] >= 0
        p_row = slot[owner[mine]]
        qx, qy = xy[mine, 0], xy[mine, 1]
        offset = np.abs((qx - mx[p_row]) * normal[p_row, 0] + (qy - my[p_row]) * normal[p_row, 1])
        on_line = _segment_sums(offset, p_row, k) / sizes[pieces] < MAX_OFFSET_M
        along = np.concatenate([px * major[sel_row, 0] + py * major[sel_row, 1],
                                qx * major[p_row, 0] + qy * major[p_row, 1]])
        who = np.concatenate([sel_row, p_row])
        hi = np.full(k, -np.inf)
        lo = np.full(k, np.inf)
        np.maximum.at(hi, who, along)
        np.minimum.at(lo, who, along)
        out[pieces] = straight & on_line & (hi - lo >= min_length_m)  # a wall's run, not a neighbour's body
        return out


__all__ = ["LineSupport"]
