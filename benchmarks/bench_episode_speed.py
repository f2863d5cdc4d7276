"""Whole-episode speed with the 20k-ray LiDAR: the real-time factor of each paper scenario.

Run: ``.venv/bin/python benchmarks/bench_episode_speed.py [--reps 1] [--seed 0] [--duration-s S]
[--scenarios s1_baseline,...] [--casters analytic,bullet]``. Runs the ``companion`` tree with
``--perception lidar`` on each paper scenario (s1..s5, and group_size_12 as the crowded case),
whole episodes by default, once per LiDAR caster (``LidarConfig.caster``: the closed-form one
the sim uses, and Bullet's ray test, the reference), and prints per scenario and caster: the
real-time factor the episode reports (sim seconds per wall second of the tick loop); the same
per CPU second of the whole call, setup included (other load on the machine does not change
it; short runs understate it); the rays Bullet cast per scan (0 for the analytic caster); the
share of wall time spent in the scans. Then the medians, the ratio to the goal (>= 8x real
time on the 2-core dev machine) and the speed-up of the first caster over the second, measured
in this run. The episode results do not depend on speed: only ``tick_ms_*`` and
``real_time_factor`` (and the reasoner's wall-clock latency) differ between runs of one caster.
Timing numbers belong here, never in tests; the machine is shared, so
read medians, and compare two versions by running them alternately in the same period.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

from bt_companion.sim.lidar import Lidar, LidarConfig
from bt_companion.sim.runner import run_episode

SCENARIOS = ("s1_baseline", "s2_obstacles", "s3_member_leaves", "s4_member_joins", "s5_formation_change",
             "group_size_12")
GOAL_RTF = 8.0


class _ScanMeter:
    """Counts the scans, the rays Bullet cast and the wall time of ``Lidar.scan`` while installed."""

    def __init__(self) -> None:
        self.scans = 0
        self.rays = 0
        self.wall_s = 0.0
        self._orig = Lidar.scan

    def __enter__(self) -> _ScanMeter:
        orig, meter = self._orig, self

        def scan(lidar: Lidar, *args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return orig(lidar, *args, **kwargs)
            finally:
                meter.wall_s += time.perf_counter() - t0
                meter.scans += 1
                meter.rays += lidar.last_cast

        Lidar.scan = scan
        return self

    def __exit__(self, *exc: object) -> None:
        Lidar.scan = self._orig


def episode(scenario: str, seed: int, duration_s: float | None,
            caster: str = "analytic") -> tuple[float, float, float, float]:
    """(wall RTF as the episode reports it, CPU-time RTF of the call, rays cast per scan, scan share of wall)."""
    with _ScanMeter() as meter:
        c0, w0 = time.process_time(), time.perf_counter()
        r = run_episode(scenario, "companion", seed, "lidar", duration_s=duration_s,
                        lidar=LidarConfig(caster=caster))
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    sim_s = float(r["duration_s"])
    return (float(r["real_time_factor"]), sim_s / cpu, meter.rays / max(meter.scans, 1), meter.wall_s / wall)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=1, help="episodes per scenario (medians are printed)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration-s", type=float, default=None, help="shorten every episode (default: whole)")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS), help="comma-separated scenario names")
    ap.add_argument("--casters", default="analytic,bullet", help="comma-separated LidarConfig.caster values")
    args = ap.parse_args(argv)
    names = [s for s in args.scenarios.split(",") if s]
    casters = [c for c in args.casters.split(",") if c]
    print(f"companion tree, LiDAR 20k rays, seed {args.seed}, {args.reps} rep(s), "
          f"{'whole episodes' if args.duration_s is None else f'{args.duration_s:g} sim-s each'}; "
          f"os.cpu_count={os.cpu_count()}, load={os.getloadavg()[0]:.1f}")
    print(f"{'scenario':<22}{'caster':<10}{'RTF wall':>10}{'RTF cpu':>10}{'rays/scan':>11}{'scans %':>9}{'ratio':>7}")
    walls: dict[str, list[float]] = {c: [] for c in casters}
    cpus: dict[str, list[float]] = {c: [] for c in casters}
    for name in names:
        for caster in casters:  # alternately, so that a load spike hits both alike
            runs = [episode(name, args.seed, args.duration_s, caster) for _ in range(args.reps)]
            w = statistics.median(r[0] for r in runs)
            c = statistics.median(r[1] for r in runs)
            rays = statistics.median(r[2] for r in runs)
            share = statistics.median(r[3] for r in runs)
            walls[caster].append(w)
            cpus[caster].append(c)
            print(f"{name:<22}{caster:<10}{w:>9.2f}x{c:>9.2f}x{rays:>11.0f}{100 * share:>8.0f}%{w / GOAL_RTF:>7.2f}",
                  flush=True)
    for caster in casters:
        mw, mc = statistics.median(walls[caster]), statistics.median(cpus[caster])
        print(f"{'median':<22}{caster:<10}{mw:>9.2f}x{mc:>9.2f}x{'':>11}{'':>9}{mw / GOAL_RTF:>7.2f}"
              f"   (goal >= {GOAL_RTF:g}x; min {min(walls[caster]):.2f}x)")
    if len(casters) > 1:
        a, b = casters[0], casters[1]
        ratios = [x / y for x, y in zip(cpus[a], cpus[b], strict=True)]
        print(f"speed-up {a} over {b} (CPU-time RTF, per scenario): median {statistics.median(ratios):.2f}x, "
              f"range {min(ratios):.2f}-{max(ratios):.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
