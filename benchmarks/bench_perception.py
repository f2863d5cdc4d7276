"""Benchmark: detection + tracking of a 20k-point scan with 12 people (target: median <= 15 ms on 2 cores).

The scene: 12 people around the robot at 2.5-7 m, two of them shoulder to shoulder 0.5 m
apart, in a walled yard with a pillar, cast by the analytic LiDAR
(``bt_companion.perception.synthetic``) on the MID-360 field of view; 20,000 returns per
scan are kept, and the people sway from scan to scan. Each scan is timed from the sensor-frame cloud to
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
    # Upward rays into open sky return nothing; cast 60,000 and keep 20,000 returns.
    rays = ray_directions(n_azimuth=1000, n_elevation=60)
    rng = np.random.default_rng(0)

    def scene(t: float) -> np.ndarray:
        """12 people around the robot (one pair shoulder to shoulder), in a walled 30 x 12 m yard.

        The group walks with the robot, so the sensor-frame scene only sways from scan to scan.
        """
        shapes = [wall(-15.0, -5.0, 15.0, -5.0), wall(-15.0, 7.0, 15.0, 7.0), wall(-15.0, -5.0, -15.0, 7.0),
                  wall(15.0, -5.0, 15.0, 7.0), Cylinder(6.0 - (t % 10.0), 4.0, 0.3, 0.0, 1.2)]
        for k in range(10):
            radius = 2.5 if k % 2 == 0 else 4.5
            a = np.radians(36.0 * k + 5.0 * np.sin(t + k))
            shapes += person(radius * np.cos(a), radius * np.sin(a), yaw=a)
        for x, y in ((6.5, -2.3), (6.5, -1.8)):  # a pair shoulder to shoulder, 0.5 m apart
            shapes += person(x, y + 0.03 * np.sin(2.0 * t))
        return cast(shapes, sensor_z_m=ext.z, directions=rays, noise_m=0.02, seed=int(rng.integers(1 << 30)))

    clouds = []
    for k in range(args.scans):
        pts = scene(0.1 * k)
        clouds.append(pts[rng.choice(pts.shape[0], size=min(20000, pts.shape[0]), replace=False)])
    n_points = [c.shape[0] for c in clouds]

    def bench(perception: PeoplePerception, label: str) -> float:
        times, cpu = [], []
        tracks: tuple = ()
        detected = []
        for k, cloud in enumerate(clouds):
            robot = RobotState(t=0.1 * k, x=0.1 * k, y=-1.6, yaw=0.0)
            start, start_cpu = time.perf_counter(), time.process_time()
            out = perception.process(cloud, 0.1 * k, robot, ext)
            times.append((time.perf_counter() - start) * 1e3)
            cpu.append((time.process_time() - start_cpu) * 1e3)
            tracks = out.tracks
            detected.append(len(out.detections.detections))
        med = statistics.median(times[5:])  # the first scans warm caches up
        p95 = float(np.percentile(times[5:], 95))
        print(f"{label}: median {med:.2f} ms  p95 {p95:.2f} ms  CPU time median {statistics.median(cpu[5:]):.2f} ms  "
              f"(detections per scan median {int(np.median(detected))} of 12 people, {len(tracks)} tracks at the end)")
        return med, statistics.median(cpu[5:])

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"scans {args.scans}, points per scan median {int(np.median(n_points))}, "
          f"threads {args.threads}, load average {load:.1f} on {os.cpu_count()} CPUs (wall times suffer from load)")
    med, cpu_med = bench(PeoplePerception(), "classical detector + tracker")
    print(f"target 15 ms: wall median {'met' if med <= 15.0 else 'NOT met'} (ratio {med / 15.0:.2f}), "
          f"CPU time median {'met' if cpu_med <= 15.0 else 'NOT met'} (ratio {cpu_med / 15.0:.2f})")
    if args.learned:
        from bt_companion.perception.learned import LearnedDetector, PillarNet

        torch.manual_seed(0)
        bench(PeoplePerception(detector=LearnedDetector(PillarNet())), "PillarNet slot (random weights) + tracker")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
