"""Tracking metrics on hand-made sequences, and the eval-perception command on a short sim run."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from bt_companion.commands import eval_perception
from bt_companion.errors import UserError
from bt_companion.perception.metrics import TrackingScore, combine

ORIGIN = np.zeros(2)


def test_precision_recall_rmse_and_range_limit():
    score = TrackingScore(range_m=8.0, gate_m=0.5)
    truth_ids = np.array([1, 2, 3])
    truth_xy = np.array([[2.0, 0.0], [3.0, 0.0], [20.0, 0.0]])  # person 3 is out of range
    # track 10 matches person 1 (0.1 m off), track 11 is clutter, person 2 is missed
    score.add(np.array([10, 11]), np.array([[2.1, 0.0], [5.0, 5.0]]), truth_ids, truth_xy, ORIGIN)
    s = score.summary()
    assert s["precision"] == pytest.approx(0.5)
    assert s["recall"] == pytest.approx(0.5)
    assert s["rmse_m"] == pytest.approx(0.1)


def test_match_across_the_range_edge_is_neither_fp_nor_fn():
    score = TrackingScore(range_m=8.0, gate_m=0.5)
    score.add(np.array([1]), np.array([[7.9, 0.0]]), np.array([5]), np.array([[8.1, 0.0]]), ORIGIN)
    s = score.summary()
    assert s["precision"] == pytest.approx(1.0)
    assert s["recall"] is None  # nobody in range


def test_id_switch_and_fragmentation_are_counted():
    score = TrackingScore()
    truth = np.array([[2.0, 0.0]])
    score.add(np.array([1]), truth, np.array([7]), truth, ORIGIN)
    score.add(np.array([]), np.zeros((0, 2)), np.array([7]), truth, ORIGIN)  # missed: interruption
    score.add(np.array([1]), truth, np.array([7]), truth, ORIGIN)  # same ID back: a fragmentation
    score.add(np.array([4]), truth, np.array([7]), truth, ORIGIN)  # new ID: a switch
    s = score.summary()
    assert s["fragmentations"] == 1
    assert s["id_switches"] == 1
    assert s["recall"] == pytest.approx(0.75)


def test_gate_refuses_far_matches_and_combine_pools_episodes():
    a, b = TrackingScore(gate_m=0.5), TrackingScore(gate_m=0.5)
    a.add(np.array([1]), np.array([[2.6, 0.0]]), np.array([1]), np.array([[2.0, 0.0]]), ORIGIN, latency_ms=3.0)
    b.add(np.array([1]), np.array([[2.0, 0.0]]), np.array([1]), np.array([[2.0, 0.0]]), ORIGIN, latency_ms=5.0)
    assert a.summary()["recall"] == 0.0
    pooled = combine([a, b])
    assert pooled["recall"] == pytest.approx(0.5)
    assert pooled["latency_ms_p50"] == pytest.approx(4.0)
    assert pooled["id_switches_per_episode"] == 0.0


def _args(**overrides):
    ns = argparse.Namespace(scenario="s1_baseline", seeds=1, seed_start=0, json=True, range_m=8.0, gate_m=0.5,
                            duration_s=3.0, warmup_s=0.5, detector="classical", weights=None, drive="follow")
    for key, value in overrides.items():
        setattr(ns, key, value)
    return ns


def test_eval_perception_runs_a_short_lidar_episode(capsys):
    assert eval_perception.run(_args()) == 0
    result = json.loads(capsys.readouterr().out)
    for key in ("precision", "recall", "rmse_m", "id_switches_per_episode", "fragmentations_per_episode",
                "latency_ms_p50", "per_episode", "meets_targets"):
        assert key in result
    assert result["per_episode"][0]["scans"] >= 20
    assert result["recall"] > 0.8  # three people walking beside the robot in the open
    assert result["rmse_m"] < 0.15


@pytest.mark.parametrize(
    ("overrides", "message"),
    [({"seeds": 0}, "--seeds"), ({"gate_m": 0.0}, "--gate-m"), ({"scenario": "nope"}, "unknown scenario"),
     ({"detector": "learned"}, "weights")],
)
def test_eval_perception_bad_input_is_a_user_error(overrides, message):
    with pytest.raises(UserError, match=message):
        eval_perception.run(_args(**overrides))
