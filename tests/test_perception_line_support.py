"""LineSupport: wall fragments told apart from bodies, all pieces at once as one piece at a time."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bt_companion.perception.line_support import LineSupport

CELL = 0.1


def _one_piece(occupied: np.ndarray, origin: np.ndarray, xy: np.ndarray, cells: np.ndarray, sensor: np.ndarray,
               min_length: float) -> bool:
    """The rule for one piece, written out directly (windowed slice, eigh of the covariance)."""
    mean_p = xy.mean(axis=0)
    if xy.shape[0] > 1 and math.sqrt(max(np.linalg.eigvalsh(np.cov((xy - mean_p).T))[0], 0.0)) > 0.03:
        return False
    radius = max(0.8, 0.1 * float(np.hypot(*(mean_p - sensor))))
    c = np.floor(mean_p / CELL).astype(np.int64) - origin
    r = int(math.ceil(radius / CELL))
    i0, j0 = max(int(c[0]) - r, 0), max(int(c[1]) - r, 0)
    window = occupied[i0:int(c[0]) + r + 1, j0:int(c[1]) + r + 1].copy()
    own = cells - np.array([i0, j0])
    inside = (own >= 0).all(axis=1) & (own[:, 0] < window.shape[0]) & (own[:, 1] < window.shape[1])
    window[own[inside, 0], own[inside, 1]] = False
    ij = np.argwhere(window)
    if ij.shape[0] < 4:
        return False
    local = (ij + np.array([i0, j0]) + origin + 0.5) * CELL
    local = local[np.hypot(*(local - mean_p).T) <= radius]
    if local.shape[0] < 4:
        return False
    mean = local.mean(axis=0)
    evals, evecs = np.linalg.eigh(np.cov((local - mean).T))
    if math.sqrt(max(float(evals[0]), 0.0)) > 0.03 + 0.3 * CELL:
        return False
    if float(np.abs((xy - mean) @ evecs[:, 0]).mean()) >= 0.06:
        return False
    along = np.concatenate([local, xy]) @ evecs[:, 1]
    return float(along.max() - along.min()) >= min_length


def _scene(rng: np.random.Generator) -> tuple[np.ndarray, list[np.ndarray]]:
    """Walls (straight runs of returns), a corner, and bodies (curved arcs), as 2D returns and pieces."""
    pts, pieces = [], []
    start = 0

    def add(p: np.ndarray, cut: bool) -> None:
        nonlocal start
        pts.append(p)
        if cut:  # the wall falls apart into 0.5 m pieces
            along = np.argsort(p[:, 0] * 7.3 + p[:, 1])
            for chunk in np.array_split(along, max(1, p.shape[0] // 25)):
                pieces.append(start + chunk)
        else:
            pieces.append(start + np.arange(p.shape[0]))
        start += p.shape[0]

    for _ in range(3):
        a, b = rng.uniform(-6, 6, 2), rng.uniform(0, math.pi)
        t = rng.uniform(0, rng.uniform(0.5, 4.0), 150)
        wall = a + np.outer(t, [math.cos(b), math.sin(b)]) + rng.normal(0, 0.008, (150, 2))
        add(wall, cut=True)
    for _ in range(4):
        centre, facing = rng.uniform(-6, 6, 2), rng.uniform(-math.pi, math.pi)
        ang = facing + rng.uniform(-1.2, 1.2, 60)
        add(centre + np.c_[0.2 * np.cos(ang), 0.12 * np.sin(ang)], cut=False)
    leg = np.linspace(0, 1.5, 60)
    corner = np.concatenate([np.c_[leg, np.zeros(60)], np.c_[np.zeros(60), leg]])
    add(corner + rng.uniform(-4, 4, 2), cut=True)
    return np.concatenate(pts), pieces


@pytest.mark.parametrize("seed", range(12))
def test_all_pieces_at_once_agree_with_the_rule_for_one(seed):
    rng = np.random.default_rng(seed)
    xy, pieces = _scene(rng)
    idx = np.floor(xy / CELL).astype(np.int64)
    origin = idx.min(axis=0)
    idx -= origin
    occupied = np.zeros(tuple(idx.max(axis=0) + 1), dtype=bool)
    occupied[idx[:, 0], idx[:, 1]] = True
    sensor = rng.uniform(-8, 8, 2)
    support = LineSupport(occupied, origin, CELL)
    got = support.continue_lines([xy[p] for p in pieces], [idx[p] for p in pieces], sensor, 1.2)
    want = [_one_piece(occupied, origin, xy[p], idx[p], sensor, 1.2) for p in pieces]
    assert got.tolist() == want
    assert [support.continues_line(xy[p], idx[p], sensor, 1.2) for p in pieces] == want


def test_fragments_of_a_long_wall_are_found_and_bodies_are_not():
    rng = np.random.default_rng(3)
    wall = np.c_[np.linspace(0.0, 4.0, 400), 3.0 + rng.normal(0, 0.005, 400)]
    ang = rng.uniform(-1.2, 1.2, 60)
    body = np.array([2.0, 1.0]) + np.c_[0.2 * np.sin(ang), -0.12 * np.cos(ang)]
    xy = np.concatenate([wall, body])
    idx = np.floor(xy / CELL).astype(np.int64)
    origin = idx.min(axis=0)
    idx -= origin
    occupied = np.zeros(tuple(idx.max(axis=0) + 1), dtype=bool)
    occupied[idx[:, 0], idx[:, 1]] = True
    fragment, person = np.arange(180, 230), np.arange(400, 460)
    out = LineSupport(occupied, origin, CELL).continue_lines([xy[fragment], xy[person]], [idx[fragment], idx[person]],
                                                             np.array([2.0, -2.0]), 1.2)
    assert out.tolist() == [True, False]
    # the same fragment alone, with no wall beside it, is no wall fragment
    lone = np.zeros_like(occupied)
    lone[idx[fragment, 0], idx[fragment, 1]] = True
    assert not LineSupport(lone, origin, CELL).continues_line(xy[fragment], idx[fragment], np.array([2.0, -2.0]), 1.2)


def test_no_pieces_and_empty_pieces():
    support = LineSupport(np.zeros((3, 3), dtype=bool), np.zeros(2, dtype=np.int64), CELL)
    assert support.continue_lines([], [], np.zeros(2), 1.2).shape == (0,)
    with pytest.raises(ValueError, match="no empty piece"):
        support.continue_lines([np.zeros((0, 2))], [np.zeros((0, 2), dtype=np.int64)], np.zeros(2), 1.2)
