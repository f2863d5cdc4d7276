"""benchmarks/train_detector.py: labels, scores, data caching, and a few training steps that lower the loss."""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from bt_companion.perception.detect import ClassicalDetector
from bt_companion.perception.learned import PieceNet, PointNetConfig, piece_batch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))

import train_detector as td  # benchmarks/ is not a package: found through the path above


def test_match_nearest_is_one_to_one_nearest_pairs_first_within_the_gate():
    a = np.array([[0.0, 0.0], [0.3, 0.0], [5.0, 5.0]])
    b = np.array([[0.25, 0.0], [0.0, 0.1]])
    # (1, 0) at 0.05 m and (0, 1) at 0.1 m come first; a[2] has nobody within the gate
    assert td.match_nearest(a, b, 0.35).tolist() == [1, 0, -1]
    # one person, two pieces: only the nearer piece gets them
    assert td.match_nearest(np.array([[0.0, 0.0], [0.2, 0.0]]), np.array([[0.15, 0.0]]), 0.35).tolist() == [-1, 0]
    assert td.match_nearest(a, np.zeros((0, 2)), 0.35).tolist() == [-1, -1, -1]


def test_labels_and_targets_are_in_the_piece_frame():
    pts = np.array([[0.0, 4.9, 1.0], [0.1, 5.0, 0.5], [-0.1, 5.0, 1.5], [0.0, 5.1, 0.3]] * 3)
    pts = np.concatenate([pts, pts + np.array([3.0, 0.0, 0.0])])  # a second piece 3 m to the side
    batch = piece_batch(pts, [np.arange(12), np.arange(12, 24)], np.zeros(2), 0.4, PointNetConfig(n_points=8))
    truth = np.array([[0.05, 5.2]])  # 0.2 m behind the first piece's centroid, 0.05 m to its right (+x)
    label, target = td.label_pieces(batch, batch.centroid, truth, gate_m=0.35)
    assert label.tolist() == [1.0, 0.0]
    np.testing.assert_allclose(target[0], [0.2, -0.05], atol=1e-6)  # along the ray (+y), across (left is -x)
    np.testing.assert_allclose(target[1], [0.0, 0.0])


def test_visible_people_counts_band_points_around_each_person():
    pts = np.concatenate([np.full((10, 3), [1.0, 0.0, 1.0]), np.full((3, 3), [4.0, 0.0, 1.0])])
    vis = td.visible_people(pts, np.array([[1.1, 0.0], [4.0, 0.0], [8.0, 0.0]]), min_points=8)
    assert vis.tolist() == [True, False, False]
    assert td.visible_people(np.zeros((0, 3)), np.array([[0.0, 0.0]]), 8).tolist() == [False]


def test_detection_counts_range_gate_and_visibility():
    c = td.DetectionCounts()
    truth = np.array([[2.0, 0.0], [4.0, 0.0], [9.0, 0.0], [6.0, 0.0]])
    visible = np.array([True, True, True, False])
    det = np.array([[2.1, 0.0], [4.6, 0.0], [8.9, 0.0], [6.0, 0.05]])
    c.add(det, truth, visible, np.zeros(2), range_m=8.0, gate_m=0.5)
    s = c.summary()
    # in range: detections at 2.1 (hit), 4.6 (0.6 m off: a miss and a false positive), 6.0 (hit, of a hidden person)
    assert s["precision"] == pytest.approx(2 / 3)
    assert s["recall"] == pytest.approx(1 / 2)  # visible in range: the people at 2 and 4 m
    assert s["recall_all"] == pytest.approx(2 / 3)
    assert s["centre_error_m"] == pytest.approx(0.1)
    assert math.isnan(td.DetectionCounts().summary()["precision"])


def test_seed_ranges_are_checked():
    with pytest.raises(SystemExit):
        td.parse_args(["--train-seed", "5"])
    with pytest.raises(SystemExit):
        td.parse_args(["--train-seed", "2000000", "--val-seed", "2000010"])
    args = td.parse_args(["--quick"])
    assert args.train_scenes <= 12 and "runs" in str(args.out)


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    """Two training scenes and one validation scene, 3 scans each, through the real cache."""
    cache = tmp_path_factory.mktemp("cache")
    spec = td.DataSpec(td.TRAIN_SEED, 2, 3, 0.35, 32, 52.0)
    data = td.build_dataset(spec, workers=1, cache=cache, label="train")
    val = td.build_dataset(replace(spec, first_seed=td.VAL_SEED, scenes=1), workers=1, cache=cache, label="val")
    return cache, spec, data, val


@pytest.mark.slow
def test_dataset_is_cached_and_read_back_identically(tiny_data):
    cache, spec, data, _ = tiny_data
    files = sorted(cache.glob("train_*.npz"))
    assert len(files) == 1 and spec.key() in files[0].name
    again = td.build_dataset(spec, workers=1, cache=cache, label="train")
    for name in td.Dataset.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(again, name), getattr(data, name), err_msg=name)
    assert data.scans == 6 and data.points.shape[1:] == (5, 32)
    assert 0 < data.label.sum() < data.label.shape[0]  # people and clutter both
    assert np.all(np.diff(data.scan) >= 0) and data.scan.max() == 5


@pytest.mark.slow
def test_chunked_loss_and_prediction_equal_the_whole_batch(tiny_data):
    _, _, data, _ = tiny_data
    torch.manual_seed(1)
    model = PieceNet(PointNetConfig(n_points=32)).eval()
    whole = td.mean_loss(model, data, 1.7, chunk=10**6)
    assert td.mean_loss(model, data, 1.7, chunk=7) == pytest.approx(whole, rel=1e-5)
    p1, c1 = td.predict_all(model, data, chunk=10**6)
    p2, c2 = td.predict_all(model, data, chunk=5)
    np.testing.assert_allclose(p1, p2, rtol=1e-5)
    np.testing.assert_allclose(c1, c2, atol=1e-6)


@pytest.mark.slow
def test_a_few_training_steps_lower_the_loss(tiny_data):
    _, _, data, val = tiny_data
    torch.manual_seed(0)
    model = PieceNet(PointNetConfig(n_points=32))
    n_pos = float(data.label.sum())
    pos_weight = (data.label.shape[0] - n_pos) / n_pos
    before = td.mean_loss(model, data, pos_weight)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(0)
    for _ in range(30):
        td.train_epoch(model, data, opt, batch_size=32, pos_weight=pos_weight, gen=gen)
    after = td.mean_loss(model, data, pos_weight)
    assert after < 0.5 * before, (before, after)
    ev = td.evaluate(model, val, ClassicalDetector())
    assert set(ev) == {"piece", "learned", "classical", "learned_recall_by_height"}
    assert 0.0 <= ev["piece"]["recall"] <= 1.0
