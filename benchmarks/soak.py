"""Soak: an hour of sim time in one process, rotating scenarios and faults; memory and tick latency flat?

Runs the companion tree episode after episode in this one process (the way a robot runs for
hours: one interpreter, one torch, one tree after another), cycling through the paper's
scenarios and a set of faults, until ``--sim-minutes`` of sim time have passed. Every
``--window-minutes`` of sim time it prints the process's resident memory and the tick
latency (p50/p95 over the window's ticks), and at the end the change from the first window
to the last: a leak or a slowdown shows as growth.

Why a reference episode: each window holds a different mix of scenarios and faults, and a
slow fault's ticks cost more whatever the process's age, so the mix's tick p95 moves from one
window to the next without anything slowing down. At the end of every window the same
episode runs again (``REFERENCE``: s1, no fault, seed 0, the same work each time; the median
of ``REFERENCE_RUNS`` runs); its tick p95 is the like-for-like figure, and the first-to-last
change is reported on it.

    python benchmarks/soak.py                     # 60 sim minutes, 5-minute windows
    python benchmarks/soak.py --sim-minutes 10    # a shorter look
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import gc
import resource
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from bt_companion.sim.runner import run_episode
from bt_companion.sim.scenario import load_scenario

REFERENCE = ("s1_baseline", 0, None)  # scenario, seed, faults: the same work at every window's end
REFERENCE_RUNS = 3
SCENARIOS = ("s1_baseline", "s2_obstacles", "s3_member_leaves", "s4_member_joins", "s5_formation_change")
FAULT_DIR = Path(__file__).resolve().parent / "faults"


def trim_heap() -> None:
    """Give freed heap memory back to the OS (glibc ``malloc_trim``), where there is glibc.

    Why: an episode's tensors and arrays are freed when it ends, but glibc keeps the pages for
    reuse, so RSS creeps up by about 1 MB an episode with no Python object left alive (counted
    with ``gc``). Trimming between episodes separates that retention from a real leak: the
    trimmed RSS is the figure to watch.
    """
    with contextlib.suppress(OSError, AttributeError):  # not glibc: nothing to trim
        ctypes.CDLL("libc.so.6").malloc_trim(0)


def rss_mb() -> float:
    """Resident memory now (MB), from /proc where there is one, else the peak."""
    status = Path("/proc/self/status")
    if status.exists():
        for line in status.read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def fault_files() -> list[Path | None]:
    """No fault, then every fault file of benchmarks/faults/ (the fault matrix's), in turn."""
    files: list[Path | None] = [None]
    if FAULT_DIR.is_dir():
        files.extend(sorted(FAULT_DIR.glob("*.yaml")))
    return files


def run_one(scenario: str, seed: int, faults: Path | None) -> dict[str, Any]:
    kwargs: dict[str, Any] = {}
    if faults is not None:
        kwargs["faults"] = faults
    return run_episode(load_scenario(scenario), "companion", seed, "oracle", **kwargs)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-minutes", type=float, default=60.0)
    ap.add_argument("--window-minutes", type=float, default=5.0)
    ap.add_argument("--no-faults", action="store_true", help="rotate scenarios only")
    args = ap.parse_args(argv)
    faults = [None] if args.no_faults else fault_files()
    total_s, window_s = args.sim_minutes * 60.0, args.window_minutes * 60.0
    sim_t, episode, window_end = 0.0, 0, window_s
    p50s: list[float] = []
    p95s: list[float] = []
    windows: list[tuple[float, float, float, float, int]] = []
    references: list[tuple[float, float]] = []  # the reference episode's tick p50, p95 at each window's end
    collisions_moving = 0
    wall0 = time.perf_counter()
    print(f"soak: {args.sim_minutes:g} sim minutes, windows of {args.window_minutes:g} min, "
          f"{len(SCENARIOS)} scenarios x {len(faults)} fault settings", flush=True)
    print("| window (sim min) | episodes | RSS MB (after malloc_trim) | tick p50 ms (median of episodes) | "
          "tick p95 ms (median) | reference episode tick p50 / p95 ms |", flush=True)
    print("|---|---|---|---|---|---|", flush=True)
    while sim_t < total_s:
        scenario = SCENARIOS[episode % len(SCENARIOS)]
        fault = faults[(episode // len(SCENARIOS)) % len(faults)]
        result = run_one(scenario, episode, fault)
        sim_t += float(result["duration_s"])
        episode += 1
        if result.get("collisions_moving", 0):
            collisions_moving += 1
            print(f"  collision while moving: {scenario} seed {episode - 1} faults {fault.stem if fault else None}",
                  flush=True)
        gc.collect()
        trim_heap()
        # each episode reports its own tick p50/p95; a window shows the median of each over its episodes
        p50s.append(float(result["tick_ms_p50"]))
        p95s.append(float(result["tick_ms_p95"]))
        if sim_t >= window_end or sim_t >= total_s:
            p50, p95 = float(np.median(p50s)), float(np.median(p95s))
            # not counted in sim time: a probe, the same every window, run REFERENCE_RUNS times (the
            # median), so one run slowed by another process on a shared machine does not read as drift
            probes = [run_one(*REFERENCE) for _ in range(REFERENCE_RUNS)]
            gc.collect()
            trim_heap()
            windows.append((window_end / 60.0, rss_mb(), p50, p95, episode))
            references.append((float(np.median([r["tick_ms_p50"] for r in probes])),
                               float(np.median([r["tick_ms_p95"] for r in probes]))))
            print(f"| {min(window_end, sim_t) / 60.0:.1f} | {episode} | {windows[-1][1]:.0f} | {p50:.2f} | {p95:.2f} | "
                  f"{references[-1][0]:.2f} / {references[-1][1]:.2f} |", flush=True)
            p50s, p95s = [], []
            window_end += window_s
    first, last = windows[0], windows[-1]
    ref_first, ref_last = references[0][1], references[-1][1]
    print(f"episodes {episode}, sim {sim_t / 60.0:.1f} min in {time.perf_counter() - wall0:.0f} s wall; "
          f"episodes with a collision while moving: {collisions_moving}")
    print(f"RSS first -> last window: {first[1]:.0f} -> {last[1]:.0f} MB ({100.0 * (last[1] / first[1] - 1):+.1f} %); "
          f"tick p95 of the mix {first[3]:.2f} -> {last[3]:.2f} ms ({100.0 * (last[3] / first[3] - 1):+.1f} %); "
          f"of the reference episode {ref_first:.2f} -> {ref_last:.2f} ms "
          f"({100.0 * (ref_last / ref_first - 1):+.1f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
