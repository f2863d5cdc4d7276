"""Benchmark: detection + tracking of a 20k-point scan with 12 people (target: median <= 15 ms on 2 cores).

The scene is the hard case the detector is built for: a group of 12 walking in rows of
three, 0.5-0.8 m apart, beside a wall and a pillar, cast by the analytic LiDAR
(``bt_companion.perception.synthetic``) on the MID-360 field of view, 20,000 rays with
the people moving between scans. Each scan is timed from the sensor-frame cloud to
reported tracks (transform + detection + tracking: what DetectPeople runs per scan).

    .venv/bin/python benchmarks/bench_perception.py [--scans 60] [--threads 2]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=60, help="scans to time (default 60)")
    parser.add_argument("--threads", type=int, default=2, help="torch/BLAS threads (default 2)")
    parser.add_argument("--learned", action="store_true", help="also time the PillarNet slot (random weights)")
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))
    import torch

    torch.set_num_threads(args.threads)

    from bt_companion.io import SensorExtrinsic
    from bt_companion.model import RobotState
    from bt_companion.perception.pipeline import PeoplePerception
    from bt_companion.perception.synthetic import Cylinder, cast, person, ray_directions, wall

    ext = SensorExtrinsic(z=0.4)
    # Upward rays into open sky return nothing; cast 48,000 and keep 20,000 returns.
    rays = ray_directions(n_azimuth=800, n_elevation=60)
    rng = np.random.default_rng(0)

    def scene(t: float) -> np.ndarray:
        shapes = [wall(-5.0, -6.0, 25.0, -6.0, height_m=2.0), Cylinder(6.0, 3.0, 0.3, 0.0, 1.2)]
        for row in range(4):
            for col in range(3):
                shapes += person(2.0 + 1.0 * t - 1.0 * row, -0.8 + 0.8 * col + 0.05 * row, yaw=0.0)
        pts = cast(shapes, sensor_z_m=ext.z, directions=rays, noise_m=0.02, seed=int(rng.integers(1 << 30)))
        return pts[rng.choice(pts.shape[0], size=min(20000, pts.shape[0]), replace=False)]

    clouds = [scene(0.1 * k) for k in range(args.scans)]
    n_points = [c.shape[0] for c in clouds]

    def bench(perception: PeoplePerception, label: str) -> float:
        times = []
        tracks = ()
        for k, cloud in enumerate(clouds):
            robot = RobotState(t=0.1 * k, x=0.1 * k, y=-1.6, yaw=0.0)
            start = time.perf_counter()
            tracks = perception.process(cloud, 0.1 * k, robot, ext).tracks
            times.append((time.perf_counter() - start) * 1e3)
        med = statistics.median(times[5:])  # the first scans warm caches up
        p95 = float(np.percentile(times[5:], 95))
        print(f"{label}: median {med:.2f} ms  p95 {p95:.2f} ms  ({len(tracks)} tracks at the end)")
        return med

    print(f"scans {args.scans}, points per scan median {int(np.median(n_points))}, "
          f"threads {args.threads}")
    med = bench(PeoplePerception(), "classical detector + tracker")
    print(f"target 15 ms: {'met' if med <= 15.0 else 'NOT met'} (ratio {med / 15.0:.2f})")
    if args.learned:
        from bt_companion.perception.learned import LearnedDetector, PillarNet

        torch.manual_seed(0)
        bench(PeoplePerception(detector=LearnedDetector(PillarNet())), "PillarNet slot (random weights) + tracker")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
