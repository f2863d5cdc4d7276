"""Record what each detector sees in LiDAR episodes, so the tracker can be replayed offline.

The robot in ``eval-perception`` is driven by the ground truth, never by the tracks, and
the detectors do not read the tracker: the detections of an episode are therefore fixed
once the scenario, the seed and the detector are, and the tracker (the part this file's
companion, ``benchmarks/perception_errors.py``, diagnoses and tunes) can be replayed on
them in a fraction of a second instead of re-running the simulator and the detectors.

Per scan it stores the sensor pose, every detection (x, y, score, hidden_frac, n_points,
height, width) per detector, the ids and odom positions of the people present, and for
each of them the raw returns within 0.35 m (so a miss can be told: not in view at all,
or seen but not detected).

Usage::

    python benchmarks/record_detections.py --scenario s1_baseline s2_obstacles --seeds 0 1 2 \
        --detector classical learned --out /tmp/perc_cache
"""

from __future__ import annotations

import argparse
import pickle
import time
from argparse import Namespace
from pathlib import Path
from typing import Any

import numpy as np

from bt_companion.commands.eval_perception import _Companion, build_detectors
from bt_companion.perception.detect import ClassicalDetector, DetectorConfig
from bt_companion.perception.transform import sensor_to_odom


def record(scenario_name: str, seed: int, detectors: list[str], weights: str | None,
           variants: dict[str, dict[str, Any]] | None = None) -> dict:
    """One episode (the eval-perception driver and scan loop), every detector's detections per scan.

    ``variants`` adds classical detectors with other settings (name -> DetectorConfig overrides).
    """
    from bt_companion.sim.scenario import load_scenario
    from bt_companion.sim.simulation import SimConfig, Simulation

    scenario = load_scenario(scenario_name)
    dets = build_detectors(Namespace(detector=detectors, weights=weights))
    for name, over in (variants or {}).items():
        dets[name] = ClassicalDetector(DetectorConfig.from_dict(over))
    scans: list[dict] = []
    with Simulation(scenario, seed, SimConfig(perception="lidar")) as sim:
        driver = _Companion(sim)
        period = 1.0 / sim.config.lidar.rate_hz
        k = 0
        while k * period <= scenario.duration_s + 1e-9:
            sim.advance_to(k * period)
            k += 1
            frame = sim.sensor_frame()
            if frame.points is None or frame.points_t is None:
                continue
            odom, sensor = sensor_to_odom(frame.points, frame.robot, frame.extrinsic)
            per_det = {}
            per_cells = {}
            for name, det in dets.items():
                res = det.detect(odom, sensor, sensor_z_m=frame.extrinsic.z)
                per_det[name] = np.array([[d.x, d.y, d.score, d.hidden_frac, d.n_points, d.height_m, d.width_m]
                                          for d in res.detections], dtype=float).reshape(-1, 7)
                per_cells[name] = (res.obstacles.astype(np.float32),
                                   tuple(c.astype(np.float32) for c in res.detection_cells))
            sim.robot.command(driver.command(), sim.t)
            rot, trans = sim.robot.world_to_odom()
            pp = sim.people
            present = np.flatnonzero(pp.present)
            truth_xy = pp.pos[present] @ rot.T + trans
            truth_v = pp.vel[present] @ rot.T
            ok = np.isfinite(odom).all(axis=1) & (odom[:, 2] > 0.15)
            xy = odom[ok, :2]
            near = [int((np.hypot(*(xy - p).T) < 0.35).sum()) for p in truth_xy]
            scans.append({
                "t": float(frame.points_t), "sensor": np.array([sensor.x, sensor.y, sensor.yaw]),
                "dets": per_det, "cells": per_cells, "truth_ids": np.array(sim.ids)[present], "truth_xy": truth_xy,
                "truth_v": truth_v, "truth_returns": np.array(near, dtype=int),
            })
        companions = sorted(sim.companions())
    return {"scenario": scenario.name, "seed": seed, "detectors": detectors, "scans": scans,
            "companions": companions}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", nargs="+", required=True)
    ap.add_argument("--seeds", nargs="+", type=int, required=True)
    ap.add_argument("--detector", nargs="+", default=["classical", "learned"])
    ap.add_argument("--weights", default=None)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--variant", nargs="*", default=[],
                    help="extra classical detectors, NAME:key=value,key=value (DetectorConfig overrides)")
    args = ap.parse_args()
    variants: dict[str, dict[str, Any]] = {}
    for item in args.variant:
        name, _, spec = item.partition(":")
        over: dict[str, Any] = {}
        for kv in filter(None, spec.split(",")):
            k, v = kv.split("=", 1)
            over[k] = int(v) if v.lstrip("-").isdigit() else float(v)
        variants[name] = over
    args.out.mkdir(parents=True, exist_ok=True)
    for sc in args.scenario:
        for seed in args.seeds:
            path = args.out / f"{sc}_{seed}.pkl"
            if path.exists():
                continue
            start = time.process_time()
            data = record(sc, seed, args.detector, args.weights, variants)
            with open(path, "wb") as f:
                pickle.dump(data, f)
            print(f"{sc} seed {seed}: {len(data['scans'])} scans, {time.process_time() - start:.1f} s CPU", flush=True)


if __name__ == "__main__":
    main()
