"""Benchmark: per-scan time of each people detector on 20k-point scans of 12 people among street clutter.

Targets (issue 15, medians on CPU): classical <= 10 ms, learned <= 15 ms a scan.

The scene (``SCENE``, built for this benchmark): the robot stands in a plaza with 12 people
in view, walking slow loops around it at 1.8-6 m (two of them shoulder to shoulder, one a
child; heights drawn from 1.1-2.0 m), with lamp posts, sign poles, bins, a parking meter, a
bollard row and a bike stand around them at 6.5-8 m. The simulator's LiDAR (the articulated bodies, MID-360 field of
view, 2 cm range noise) casts 64,000 rays a scan and 20,000 of the returns are kept, as a
20k-point driver output. Scans are cast first; only perception is timed.

Every detector runs on the same scans with a PeoplePerception (tracker) of its own, and
the detectors take turns going first from scan to scan, so both see the same load and
neither always runs on caches the other warmed: the ratio between them is measured in one
run, which on a shared, loaded machine is the number to trust (absolute times move with
the load; the load average is printed). Two times per scan: the detector's ``detect``
alone, and the whole per-scan pipeline (sensor-to-odom transform, detection, tracking:
what DetectPeople costs a tick). The targets are judged on the pipeline, the stricter one.

    .venv/bin/python benchmarks/bench_perception.py [--scans 120] [--threads 2] [--weights FILE] [--untrained]

The learned detector is timed when weights exist (``--weights``, default the shipped
checkpoint); ``--untrained`` times a randomly initialised network of the default
architecture instead when there are none (its time is the architecture's, not a
trained detector's: the proposals and the forward pass are the same work).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time
from pathlib import Path

import numpy as np

TARGETS_MS = {"classical": 10.0, "learned": 15.0}
POINTS = 20000
#: rays cast a scan: about a third return (the rest go up into open sky), so enough to keep POINTS
RAYS = 64000


def _scene_text() -> str:
    """12 people walking loops around a standing robot at the origin, and street clutter in view."""
    people = []
    # (loop radius m, start angle deg, speed m/s); the last two walk shoulder to shoulder, 0.5 m apart
    loops = [(1.8, 10, 0.5), (2.4, 75, 0.6), (3.0, 140, 0.55), (3.6, 200, 0.7), (4.2, 260, 0.6), (4.8, 320, 0.65),
             (5.4, 30, 0.6), (6.0, 100, 0.5), (2.8, 250, 0.5), (4.5, 170, 0.7), (5.0, 290, 0.6), (5.5, 290, 0.66)]
    for k, (radius, a0_deg, speed) in enumerate(loops):
        a0 = math.radians(a0_deg)
        sign = -1 if k in (1, 4, 8) else 1
        loop = [[round(radius * math.cos(a0 + sign * 2 * math.pi * i / 16), 2),
                 round(radius * math.sin(a0 + sign * 2 * math.pi * i / 16), 2)] for i in range(1, 17)] * 4
        start = [round(radius * math.cos(a0), 2), round(radius * math.sin(a0), 2)]
        extra = ", height_m: 1.2" if k == 5 else ""
        group = "pair" if k >= 10 else ("companion" if k == 0 else f"g{k}")
        people.append(f"  - {{id: {k + 1}, start: {start}, speed_mps: {speed}, path: {loop}, group: {group}{extra}}}")
    clutter = [
        "  - {cylinder: {center: [3.0, -7.2], radius: 0.10, height_m: 4.5}}",  # lamp posts
        "  - {cylinder: {center: [-6.3, 3.5], radius: 0.11, height_m: 4.8}}",
        "  - {cylinder: {center: [7.0, 2.0], radius: 0.04, height_m: 2.5}}",  # sign poles
        "  - {cylinder: {center: [-2.5, -7.0], radius: 0.035, height_m: 2.3}}",
        "  - {cylinder: {center: [-7.2, -1.0], radius: 0.30, height_m: 1.0}}",  # bins
        "  - {cylinder: {center: [1.0, 7.0], radius: 0.27, height_m: 1.2}}",
        "  - {cylinder: {center: [6.6, -4.0], radius: 0.10, height_m: 1.35}}",  # a parking meter
        *(f"  - {{cylinder: {{center: [{x}, -6.5], radius: 0.10, height_m: 0.9}}}}" for x in (-4.5, -3.0, -1.5, 0.0)),
        *(f"  - {{box: {{center: [{x}, 6.8], size: [0.05, 0.7], height_m: 0.8}}}}" for x in (-3.6, -2.8, -2.0)),
    ]
    return "\n".join([
        "format: bt_companion.scenario/1",
        "name: bench_perception_plaza",
        "duration_s: 60",
        "world: {bounds_m: {x: [-12, 12], y: [-10, 10]}, wall_height_m: 3.0}",
        "robot: {start: [0.0, 0.0, 0.0]}",
        "people:", *people,
        "obstacles:", *clutter,
        "randomize: {body_height_m: [1.1, 2.0], lidar_dropout: 0.05}",
        "",
    ])


def cast_scans(n: int, seed: int = 0) -> tuple[list[np.ndarray], list[float], list, list[np.ndarray], object]:
    """``n`` scans of the scene: sensor-frame clouds of at most 20,000 returns, stamps, robot states, the
    positions (odom) of the people within 8 m, and the sensor extrinsic."""
    from bt_companion.sim.lidar import LidarConfig
    from bt_companion.sim.scenario import parse_scenario
    from bt_companion.sim.simulation import SimConfig, Simulation

    scenario = parse_scenario(_scene_text(), "bench_perception_plaza.yaml")
    rng = np.random.default_rng(seed)
    clouds, stamps, robots, in_view = [], [], [], []
    config = SimConfig(perception="lidar", lidar=LidarConfig(points=RAYS))
    with Simulation(scenario, seed, config) as sim:
        for k in range(1, n + 1):
            sim.advance_to(0.1 * k)
            frame = sim.sensor_frame()
            pts = frame.points
            if pts.shape[0] > POINTS:
                pts = pts[np.sort(rng.choice(pts.shape[0], size=POINTS, replace=False))]
            clouds.append(pts)
            stamps.append(float(frame.points_t))
            robots.append(frame.robot)
            d = np.linalg.norm(sim.people.pos - np.array([sim.robot.x, sim.robot.y]), axis=1)
            rot, trans = sim.robot.world_to_odom()
            in_view.append(sim.people.pos[sim.people.present & (d <= 8.0)] @ rot.T + trans)
        extrinsic = config.extrinsic
    return clouds, stamps, robots, in_view, extrinsic


def _detectors(args: argparse.Namespace) -> dict[str, object]:
    from bt_companion.perception import factory

    out: dict[str, object] = {"classical": factory.make_detector("classical")}
    weights = Path(args.weights) if args.weights else None
    if weights is not None and not weights.is_file():
        raise SystemExit(f"error: --weights: no such file: {weights}")
    if weights is None and hasattr(factory, "default_weights_path"):
        weights = factory.default_weights_path()
    if weights is not None and weights.is_file():
        out["learned"] = factory.make_detector("learned", weights=str(weights))
    elif args.untrained:
        import torch

        from bt_companion.perception import learned

        torch.manual_seed(0)
        out["learned (untrained)"] = learned.LearnedDetector(learned.PieceNet())
    else:
        print(f"learned: not timed (no weights at {weights}; pass --weights FILE, or --untrained to time the "
              f"architecture with random weights)")
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=120, help="scans to time (default 120; the first 5 warm up)")
    parser.add_argument("--threads", type=int, default=2, help="torch/BLAS threads (default 2)")
    parser.add_argument("--weights", default=None, help="learned detector checkpoint (default: the shipped one)")
    parser.add_argument("--untrained", action="store_true",
                        help="without weights, time a randomly initialised learned detector")
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))
    import torch

    torch.set_num_threads(args.threads)
    from bt_companion.perception.pipeline import PeoplePerception

    detectors = _detectors(args)  # a bad --weights fails before the scans are cast
    t0 = time.perf_counter()
    clouds, stamps, robots, in_view, extrinsic = cast_scans(args.scans)
    cast_s = time.perf_counter() - t0
    names = list(detectors)
    timed = {}

    class Timed:
        def __init__(self, inner) -> None:
            self.inner, self.name, self.ms = inner, inner.name, []

        def detect(self, points, sensor, sensor_z_m=0.4):
            start = time.perf_counter()
            out = self.inner.detect(points, sensor, sensor_z_m=sensor_z_m)
            self.ms.append((time.perf_counter() - start) * 1e3)
            return out

    for name in names:
        timed[name] = Timed(detectors[name])
    lanes = {name: PeoplePerception(detector=timed[name]) for name in names}
    wall = {name: [] for name in names}
    cpu = {name: [] for name in names}
    found = {name: [] for name in names}
    false = {name: [] for name in names}
    for k, cloud in enumerate(clouds):
        for name in names[k % len(names):] + names[:k % len(names)]:  # take turns going first
            start, start_cpu = time.perf_counter(), time.process_time()
            out = lanes[name].process(cloud, stamps[k], robots[k], extrinsic)
            wall[name].append((time.perf_counter() - start) * 1e3)
            cpu[name].append((time.process_time() - start_cpu) * 1e3)
            xy = out.detections.positions().reshape(-1, 2)
            near = np.linalg.norm(xy[:, None, :] - in_view[k][None, :, :], axis=2).min(axis=1, initial=np.inf) \
                <= 0.5 if len(in_view[k]) else np.zeros(len(xy), dtype=bool)
            found[name].append(int(near.sum()))
            false[name].append(int((~near).sum()))

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    n_points, n_people = np.median([c.shape[0] for c in clouds]), np.median([len(v) for v in in_view])
    print(f"scans {len(clouds)} (cast in {cast_s:.1f} s, not timed), points per scan median {n_points:g}, "
          f"people within 8 m median {n_people:g}, "
          f"threads {args.threads}, load average {load:.1f} on {os.cpu_count()} CPUs (wall times move with the load)")
    med = {}
    for name in names:
        w, c, d = wall[name][5:], cpu[name][5:], timed[name].ms[5:]
        med[name] = statistics.median(w)
        target = TARGETS_MS.get(name.split()[0])
        verdict = "" if target is None else \
            f"  target {target:g} ms: {'met' if med[name] <= target else 'NOT met'} ({med[name] / target:.2f} of it)"
        print(f"{name:>20}: per scan median {med[name]:.2f} ms (p95 {np.percentile(w, 95):.2f}, CPU median "
              f"{statistics.median(c):.2f}); detect() alone median {statistics.median(d):.2f} ms; "
              f"per scan median {np.median(found[name][5:]):g} detections on people, "
              f"{np.median(false[name][5:]):g} elsewhere{verdict}")
    if len(names) > 1:
        base = names[0]
        for name in names[1:]:
            ratio = np.array(wall[name][5:]) / np.array(wall[base][5:])
            print(f"{name} / {base}: ratio of medians {med[name] / med[base]:.2f}, median of per-scan ratios "
                  f"{float(np.median(ratio)):.2f} (same scans, interleaved)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
