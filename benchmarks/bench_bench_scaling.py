"""How the bench scales with workers: the same episodes with 1 worker and with 2.

Run: ``.venv/bin/python benchmarks/bench_bench_scaling.py [--episodes 8] [--sim-s 40] [--workers 2]``.
Prints the episodes per hour of ``bench --workers 1`` (one after another in this process) and
of ``--workers N`` (the local process pool: a fresh process an episode, forked from a
forkserver that has imported the runner), and their ratio, measured in one run, so the two
share the machine's load. The episodes are ``--episodes`` seeds of the companion tree on
s1_baseline, ``--sim-s`` seconds each, oracle perception (no LiDAR), and the same in both
modes; their metrics are checked to be the same too. The ideal ratio is N; less is the
pool's overhead (a process started and the episode shipped an episode) and other load on
the CPUs. Timing numbers belong here, never in tests; the machine is shared, so run it when
it is quiet and say how loaded it was. The default episode is a whole one (40 s, as the
paper's scenarios): with 10 s episodes the pool's start-up per episode (about 0.5 s) is a
large share, and the ratio (1.15x measured 2026-12-18) says more about that than about a
bench; with whole episodes it was 1.85x (920 and 1700 episodes/h, load 1.6 before the run).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

from bt_companion.sim.bench import run_jobs

#: Metrics that are the wall clock's, not the episode's (they differ between any two runs).
TIMING = {"tick_ms_p50", "tick_ms_p95", "real_time_factor", "reasoner_latency_s", "tick_overruns"}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=8, help="episodes in each mode (default 8)")
    parser.add_argument("--sim-s", type=float, default=40.0, help="simulated seconds an episode (default 40)")
    parser.add_argument("--workers", type=int, default=2, help="workers of the parallel run (default 2)")
    parser.add_argument("--tree", default="companion", help="tree (default companion)")
    parser.add_argument("--scenario", default="s1_baseline", help="scenario (default s1_baseline)")
    args = parser.parse_args(argv)
    if not 1 <= args.episodes <= 1000 or not 2 <= args.workers <= 256 or not 0 < args.sim_s <= 600:
        print("error: --episodes must be in 1..1000, --workers in 2..256, --sim-s in (0, 600]", file=sys.stderr)
        return 2
    jobs = [{"scenario": args.scenario, "tree": args.tree, "seed": seed, "perception": "oracle",
             "duration_s": args.sim_s} for seed in range(args.episodes)]
    load = os.getloadavg()[0]
    rates: dict[int, float] = {}
    results: dict[int, list[dict]] = {}
    for workers in (1, args.workers):
        t0 = time.perf_counter()
        results[workers] = run_jobs(jobs, workers)
        elapsed = time.perf_counter() - t0
        rates[workers] = 3600.0 * len(jobs) / elapsed
        print(f"workers {workers}: {len(jobs)} episodes in {elapsed:.1f} s = {rates[workers]:.0f} episodes/h",
              flush=True)
    same = all({k: v for k, v in a.items() if k not in TIMING} == {k: v for k, v in b.items() if k not in TIMING}
               for a, b in zip(results[1], results[args.workers], strict=True))
    print(f"ratio ({args.workers} workers / 1): {rates[args.workers] / rates[1]:.2f}x "
          f"(ideal {args.workers}x; {len(os.sched_getaffinity(0))} CPUs, load average {load:.1f} before the run); "
          f"same metrics in both: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
