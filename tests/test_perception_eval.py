"""Tracking metrics on hand-made sequences, and the eval-perception command on a short sim run."""

from __future__ import annotations

import argparse
import json
import re

import numpy as np
import pytest
import torch

from bt_companion.cli import main
from bt_companion.commands import eval_perception
from bt_companion.errors import UserError
from bt_companion.perception import factory, learned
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
    assert pooled["detector_ms_p50"] is None  # nobody timed a detector


def test_detector_time_is_pooled_apart_from_the_scan_latency():
    a, b = TrackingScore(), TrackingScore()
    xy = np.array([[2.0, 0.0]])
    for ms in (1.0, 2.0, 9.0):
        a.add(np.array([1]), xy, np.array([1]), xy, ORIGIN, latency_ms=10.0 * ms, detector_ms=ms)
    b.add(np.array([1]), xy, np.array([1]), xy, ORIGIN, latency_ms=40.0, detector_ms=4.0)
    assert a.summary()["detector_ms_p50"] == pytest.approx(2.0)
    assert a.summary()["latency_ms_p50"] == pytest.approx(20.0)
    pooled = combine([a, b])
    assert pooled["detector_ms_p50"] == pytest.approx(3.0)  # median of 1, 2, 4, 9
    assert pooled["detector_ms_p95"] == pytest.approx(np.percentile([1.0, 2.0, 4.0, 9.0], 95))
    assert pooled["latency_ms_p50"] == pytest.approx(30.0)


def test_targets_compare_the_right_way_and_paper_scenarios_are_held_higher():
    pooled = {"precision": 0.96, "recall": 0.95, "rmse_m": 0.12, "id_switches_per_episode": 1.0}
    assert eval_perception.meets(pooled, eval_perception.TARGETS) == {
        "precision": True, "recall": True, "rmse_m": True, "id_switches_per_episode": True}
    strict = eval_perception.meets(pooled, eval_perception.PAPER_TARGETS)
    assert strict == {"precision": False, "recall": False, "rmse_m": False, "id_switches_per_episode": True}
    assert eval_perception.meets({**pooled, "recall": None}, eval_perception.TARGETS)["recall"] is False
    assert eval_perception.targets_for("s3_member_leaves") == (eval_perception.PAPER_TARGETS, "paper")
    assert eval_perception.targets_for("street_clutter") == (eval_perception.TARGETS, "floor")


def _args(**overrides):
    ns = argparse.Namespace(scenario=["s1_baseline"], seeds=1, seed_start=0, json=True, range_m=8.0, gate_m=0.5,
                            duration_s=3.0, warmup_s=0.5, detector=["classical"], weights=None, drive="follow")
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
    [({"seeds": 0}, "--seeds"), ({"gate_m": 0.0}, "--gate-m"),
     ({"scenario": ["s1_baseline", "nope"]}, "unknown scenario"),
     ({"detector": ["clasical"]}, "unknown detector 'clasical' \\(did you mean 'classical'\\?\\)"),
     ({"detector": ["classical", "classical"]}, "'classical' is given twice"),
     ({"weights": "w.pt"}, "--weights is for --detector learned"),
     ({"detector": ["learned"], "weights": "/no/such/w.pt"}, "--weights: no such file: /no/such/w.pt")],
)
def test_eval_perception_bad_input_is_a_user_error(overrides, message):
    with pytest.raises(UserError, match=message):
        eval_perception.run(_args(**overrides))


def test_learned_without_weights_takes_the_shipped_ones_or_says_what_is_missing(monkeypatch, tmp_path):
    missing = tmp_path / "shipped.pt"
    monkeypatch.setattr(factory, "default_weights_path", lambda: missing, raising=False)
    with pytest.raises(UserError, match=re.escape(str(missing))):  # the missing file, named
        eval_perception.run(_args(detector=["learned"]))
    monkeypatch.delattr(factory, "default_weights_path", raising=False)  # an install without shipped weights
    with pytest.raises(UserError, match="--detector learned needs --weights FILE"):
        eval_perception.run(_args(detector=["learned"]))


def test_cli_errors_are_one_line(capsys):
    assert main(["eval-perception", "--scenario", "s1_baseline", "--detector", "nope"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "error: --detector: unknown detector 'nope'; choose from classical, learned"


def _untrained_checkpoint(path):
    """A randomly initialised learned detector, saved the way training saves one."""
    torch.manual_seed(0)
    learned.save_checkpoint(learned.PieceNet(), path)
    return str(path)


@pytest.mark.slow
def test_two_detectors_are_scored_side_by_side_on_the_same_scans(capsys, tmp_path):
    weights = _untrained_checkpoint(tmp_path / "untrained.pt")
    assert eval_perception.run(_args(detector=["classical", "learned"], weights=weights)) == 0
    both = json.loads(capsys.readouterr().out)
    assert set(both["detectors"]) == {"classical", "learned"}
    assert both["detector"] == "classical"  # the top level stays the first detector's, as before
    classical, learnt = both["detectors"]["classical"], both["detectors"]["learned"]
    assert both["precision"] == classical["precision"] and both["per_episode"] == classical["per_episode"]
    for d in (classical, learnt):
        assert set(d["meets_targets"]) == set(eval_perception.PAPER_TARGETS)  # s1 is a paper scenario
        assert d["detector_ms_p50"] > 0 and d["latency_ms_p50"] >= d["detector_ms_p50"]
    # the same scans and the same truth: every scan and every person in range is counted alike
    ep_c, ep_l = classical["per_episode"][0], learnt["per_episode"][0]
    assert ep_c["scans"] == ep_l["scans"] >= 20 and ep_c["people_in_range"] == ep_l["people_in_range"] > 0
    # and running a second detector beside it changes nothing the classical detector scores
    assert eval_perception.run(_args()) == 0
    alone = json.loads(capsys.readouterr().out)
    timeless = [k for k in alone["per_episode"][0] if not k.endswith(("_p50", "_p95"))]
    assert {k: alone["per_episode"][0][k] for k in timeless} == {k: ep_c[k] for k in timeless}


def test_several_scenarios_give_a_json_list_and_an_aligned_table(capsys):
    assert eval_perception.run(_args(scenario=["s1_baseline", "street_clutter"], duration_s=1.5)) == 0
    result = json.loads(capsys.readouterr().out)
    assert [r["scenario"] for r in result["scenarios"]] == ["s1_baseline", "street_clutter"]
    assert [r["targets_table"] for r in result["scenarios"]] == ["paper", "floor"]
    out = eval_perception.table(result["scenarios"]).splitlines()  # what the command prints without --json
    assert out[0].split()[:3] == ["scenario", "detector", "seeds"] and len(out) == 3
    assert out[1].split()[:2] == ["s1_baseline", "classical"] and "(paper)" in out[1]
    assert out[2].split()[:2] == ["street_clutter", "classical"] and "(floor)" in out[2]
    value = out[1].split()[3]  # numbers are right-aligned under their headers
    assert out[0].index("precision") + len("precision") == out[1].index(value) + len(value)
