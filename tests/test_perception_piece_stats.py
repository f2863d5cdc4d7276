"""piece_stats: every per-piece statistic against the formula asked of one piece alone."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bt_companion.perception.piece_stats import piece_stats

SENSOR = np.array([0.5, -1.0])
SENSOR_Z = 0.4
FOV_UP, MARGIN = 52.0, 0.08


def _reference(pts: np.ndarray) -> dict[str, float]:
    """One piece's statistics, computed directly."""
    xy, z = pts[:, :2], pts[:, 2]
    mean = xy.mean(axis=0)
    cov = np.cov((xy - mean).T)
    evals, evecs = np.linalg.eigh(cov)
    axis = evecs[:, 1]
    along = (xy - mean) @ axis
    upper = z >= 0.5 * z.max()
    rng = np.hypot(*(xy - SENSOR).T)
    u = (mean - SENSOR) / np.hypot(*(mean - SENSOR))
    across = (xy - mean) @ np.array([-u[1], u[0]])
    return {
        "top": z.max(), "bottom": z.min(), "near": rng.min(), "minor": math.sqrt(max(evals[0], 0.0)),
        "width": np.ptp(along), "upper_width": np.ptp(along[upper]), "upper_count": int(upper.sum()),
        "top_in_view": bool(np.all(z < SENSOR_Z + rng * math.tan(math.radians(FOV_UP)) - MARGIN)),
        "half_across": 0.5 * np.ptp(across), "mean_x": mean[0], "mean_y": mean[1],
        "axis_dot": abs(float(axis @ np.array([1.0, 0.0]))),
    }


def test_every_statistic_matches_the_one_piece_formula():
    rng = np.random.default_rng(11)
    cloud = []
    pieces = []
    start = 0
    for k in range(9):
        n = int(rng.integers(3, 60))
        centre = rng.uniform(-6, 6, 2)
        stretch = np.array([[rng.uniform(0.05, 0.4), 0.0], [0.0, rng.uniform(0.01, 0.2)]])
        turn = rng.uniform(0, math.pi)
        rot = np.array([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]])
        xy = centre + rng.normal(size=(n, 2)) @ stretch @ rot.T
        z = rng.uniform(0.15, 2.1 if k % 3 else 6.0, n)  # every third piece reaches above the view
        cloud.append(np.c_[xy, z])
        pieces.append(start + rng.permutation(n))  # any order of indices
        start += n
    points = np.concatenate(cloud)
    st = piece_stats(points, pieces, SENSOR, SENSOR_Z, FOV_UP, MARGIN)
    assert st.count.tolist() == [p.shape[0] for p in pieces]
    for i, piece in enumerate(pieces):
        ref = _reference(points[piece])
        assert st.top[i] == ref["top"] and st.bottom[i] == ref["bottom"]
        assert st.near[i] == pytest.approx(ref["near"], abs=1e-12)
        assert st.mean[i] == pytest.approx([ref["mean_x"], ref["mean_y"]], abs=1e-12)
        assert st.minor[i] == pytest.approx(ref["minor"], abs=1e-9)
        assert abs(st.axis[i, 0]) == pytest.approx(ref["axis_dot"], abs=1e-6)
        assert st.width[i] == pytest.approx(ref["width"], abs=1e-9)
        assert st.upper_count[i] == ref["upper_count"]
        assert st.upper_width[i] == pytest.approx(ref["upper_width"], abs=1e-9)
        assert bool(st.top_in_view[i]) == ref["top_in_view"]
        assert st.half_across[i] == pytest.approx(ref["half_across"], abs=1e-12)
    # this seed: piece 0 reaches above the view at its range, piece 1 does not
    assert not st.top_in_view[0] and st.top_in_view[1]


def test_no_piece_or_an_empty_piece_is_refused():
    points = np.zeros((4, 3))
    with pytest.raises(ValueError, match="no empty piece"):
        piece_stats(points, [], SENSOR, SENSOR_Z, FOV_UP, MARGIN)
    with pytest.raises(ValueError, match="no empty piece"):
        piece_stats(points, [np.arange(4), np.zeros(0, dtype=np.int64)], SENSOR, SENSOR_Z, FOV_UP, MARGIN)
