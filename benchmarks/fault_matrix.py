"""The fault matrix: each fault kind against the paper's scenarios, SR % and collisions (issue 10).

    .venv/bin/python benchmarks/fault_matrix.py                      # 20 seeds, s1-s5, 2 processes
    .venv/bin/python benchmarks/fault_matrix.py --seeds 2 --scenarios s1_baseline   # smoke test

Each row is one fault file of ``benchmarks/faults/`` (one representative file per kind, plus
"the reasoner fails half its calls and answers the rest 3 s late" and odometry frozen with
stamps from the future), and "none" (no fault) first as the reference. Every episode runs the
``companion`` tree with oracle perception in a process of its own (py_trees' blackboard is
process-global), ``--workers`` at a time.

The reasoner profile ``vlm`` is, by default, the geometric reasoner behind a VLM's latency
(lognormal, mean 1.12 s: the paper's gemini-2.5-flash-lite) with a VLM backend's 6 s deadline,
so that reasoner faults hit an answer that is not its own fallback; ``--config FILE`` replaces
that run config. Oracle mode stands for detector + tracker: ``lidar_dropout`` hides tracks and
drops samples, ``lidar_noise`` adds position noise (see ``sim/faults.py``).

Each cell: ``SR % / CM % / CR %``: episodes that succeeded, that had a collision while the robot
moved (> 0.05 m/s), that had one while it stood; ``crash N`` when N episodes raised.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

from bt_companion.sim.bench import PAPER_SCENARIOS

ROOT = Path(__file__).resolve().parent
FAULTS_DIR = ROOT / "faults"
VLM_LIKE = {"reasoners": {"vlm": {"backend": "geometric", "latency": {"paper": "gemini-2.5-flash-lite"},
                                  "deadline_s": 6.0}}}
ROWS = (  # (label, fault file stem or None)
    ("none", None),
    ("reasoner_latency (+3 s)", "reasoner_latency"),
    ("reasoner_hang", "reasoner_hang"),
    ("reasoner_error (all calls)", "reasoner_error"),
    ("reasoner fails half its calls, answers the rest after 3 s", "reasoner_half_fail_slow"),
    ("reasoner_garbage", "reasoner_garbage"),
    ("reasoner_wrong", "reasoner_wrong"),
    ("lidar_dropout (50 % tracks, 30 % samples)", "lidar_dropout"),
    ("lidar_noise (0.3 m)", "lidar_noise"),
    ("odom_freeze", "odom_freeze"),
    ("odom_freeze, stamps 0.5 s in the future", "odom_freeze_future"),
    ("odom_jump (1 m, 0.2 rad)", "odom_jump"),
    ("track_nan (one track)", "track_nan"),
    ("person_teleport (3 m)", "person_teleport"),
    ("person_sprint (3 m/s)", "person_sprint"),
    ("inattentive_people", "inattentive_people"),
    ("tick_overrun (+0.3 s)", "tick_overrun"),
)


def cell_text(results: list[dict[str, Any]]) -> str:
    n = len(results)
    if n == 0:
        return "-"
    sr = 100.0 * sum(bool(r.get("success")) for r in results) / n
    moving = 100.0 * sum(int(r.get("collisions_moving") or 0) > 0 for r in results) / n
    rest = 100.0 * sum(int(r.get("collisions_at_rest") or 0) > 0 for r in results) / n
    crashed = sum("error" in r for r in results)
    text = f"{sr:.0f} / {moving:.0f} / {rest:.0f}"
    return text + (f" (crash {crashed})" if crashed else "")


def table(rows: list[str], scenarios: list[str], cells: dict[tuple[str, str], list[dict[str, Any]]]) -> str:
    lines = ["| fault | " + " | ".join(scenarios) + " |", "|---|" + "---|" * len(scenarios)]
    for label in rows:
        lines.append(f"| {label} | " + " | ".join(cell_text(cells.get((label, s), [])) for s in scenarios) + " |")
    lines += ["", "Each cell: SR % / episodes with a collision while moving % / while at rest %."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeds 0..N-1 per cell (default 20)")
    parser.add_argument("--scenarios", nargs="+", default=list(PAPER_SCENARIOS), metavar="NAME|FILE")
    parser.add_argument("--workers", type=int, default=2, help="episodes at a time, a process each (default 2)")
    parser.add_argument("--tree", default="companion", help="tree name or file (default companion)")
    parser.add_argument("--config", metavar="FILE", help="run config (default: a VLM-like geometric profile)")
    parser.add_argument("--only", nargs="+", metavar="STEM", help="only these rows (fault file stems, or none)")
    parser.add_argument("-o", "--out", metavar="FILE", help="also write the table (Markdown) here")
    args = parser.parse_args(argv)

    from bt_companion.config import load_run_config
    from bt_companion.errors import UserError
    from bt_companion.sim.bench import run_parallel
    from bt_companion.sim.faults import load_faults
    from bt_companion.sim.scenario import load_scenario

    try:
        if not 1 <= args.seeds <= 1000 or not 1 <= args.workers <= 64:
            raise UserError("--seeds must be in 1..1000 and --workers in 1..64")
        config = load_run_config(args.config) if args.config else VLM_LIKE
        names = [load_scenario(s).name for s in args.scenarios]  # every input checked before anything runs
        rows = [(label, stem) for label, stem in ROWS if not args.only or (stem or "none") in args.only]
        plans = {stem: load_faults(FAULTS_DIR / f"{stem}.yaml") for _, stem in rows if stem is not None}
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    jobs, keys = [], []
    for label, stem in rows:
        for scenario, name in zip(args.scenarios, names, strict=True):
            for seed in range(args.seeds):
                jobs.append({"scenario": scenario, "tree": args.tree, "seed": seed, "perception": "oracle",
                             "config": config, "faults": plans.get(stem) if stem else None})
                keys.append((label, name))
    cells: dict[tuple[str, str], list[dict[str, Any]]] = {}
    labels: Counter[str] = Counter()
    t0 = time.perf_counter()

    def done(index: int, result: dict[str, Any]) -> None:
        cells.setdefault(keys[index], []).append(result)
        labels.update(result.get("failure_labels") or [])
        n = sum(len(v) for v in cells.values())
        err = f" error {result['error']}" if "error" in result else ""
        print(f"[{n}/{len(jobs)}] {keys[index][0]} | {keys[index][1]} seed {result.get('seed')}: "
              f"success {result.get('success')} labels {result.get('failure_labels')}{err}", file=sys.stderr)

    try:
        run_parallel(jobs, args.workers, done, catch=True)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    text = table([label for label, _ in rows], names, cells)
    header = (f"fault matrix: tree {args.tree}, oracle perception, {args.seeds} seed(s), "
              f"{len(jobs)} episodes in {time.perf_counter() - t0:.0f} s with {args.workers} worker(s)")
    print(f"{header}\n\n{text}\n\nfailure labels over all episodes: {dict(labels) or 'none'}")
    if args.out:
        Path(args.out).write_text(f"{header}\n\n{text}\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
