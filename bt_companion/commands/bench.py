"""``bt-companion bench``: run methods (trees) x scenarios x seeds; write results.csv, the tables and plots.

By default every method (the companion, its ablations, the paper's baselines and
follow_nearest) on the paper's s1-s5, 20 seeds each, with LiDAR perception, as the paper's
robot sees. ``results.md`` has the paper's Tables I and II (SR % / CR % / CD mean ± std) with
the paper's own numbers under each of ours, and the failure labels per cell; ``success.png``
draws the success rates; ``methods_<scenario>.png`` puts each method's top-down plot of one
episode (s3, seed 0, when s3 is run) side by side, from episodes recorded under
``episodes/``. With ``--workers 1`` (the default) episodes run one after another in this
process (the py_trees blackboard is process-global); with more, each episode runs in a
process of its own, that many at a time. ``--faults FILE`` injects the same faults into
every episode. The bench resumes: each episode's row is appended to ``results.csv`` as it
finishes, and episodes already there (same method, scenario, seed, perception and faults
file) are not run again, so a stopped bench picks up where it stopped and a new method or
more seeds add to the same tables.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from bt_companion.commands import output_dir
from bt_companion.config import load_run_config
from bt_companion.errors import UserError
from bt_companion.sim.bench import DEFAULT_METHODS, PAPER_SCENARIOS

#: The episode whose top-down plots are put side by side, one a method (the paper's Fig. 4 scenario).
PICTURE_SCENARIO, PICTURE_SEED = "s3_member_leaves", 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("bench", help="methods x scenarios x seeds -> results.csv, results.md, success.png")
    parser.add_argument("--trees", nargs="+", default=list(DEFAULT_METHODS),
                        metavar="TREE", help="methods: tree files or installed tree names; a method's name is "
                                             "its tree file's name (default: all nine)")
    parser.add_argument("--scenarios", nargs="+", default=list(PAPER_SCENARIOS), metavar="NAME|FILE",
                        help="scenarios (default: the paper's s1-s5)")
    parser.add_argument("--seeds", type=int, default=20, metavar="N", help="seeds 0..N-1 per cell (default 20)")
    parser.add_argument("--perception", choices=("lidar", "oracle"), default="lidar",
                        help="lidar: the detector and tracker on simulated scans (default); oracle: true tracks")
    parser.add_argument("--config", metavar="FILE", help="run configuration YAML (reasoner profiles)")
    parser.add_argument("--faults", metavar="FILE", help="inject a bt_companion.faults/1 file into every episode")
    parser.add_argument("--no-gate", action="store_true",
                        help="sim only: run without the robot's command gate, to measure a controller alone "
                             "(the ablation without the CBF); a robot always keeps its gate")
    parser.add_argument("--workers", type=int, default=1, metavar="N",
                        help="episodes at a time, each in its own process (default 1: in this process)")
    parser.add_argument("-o", "--out", required=True, metavar="DIR",
                        help="folder for results.csv, results.md, success.png, methods_*.png, episodes/")
    parser.add_argument("--json", action="store_true", help="also print the aggregated table as JSON")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from bt_companion.sim.bench import (
        CsvAppender,
        aggregate,
        episode_key,
        label_counts,
        labels_table,
        paper_layout,
        plot_success,
        read_csv,
        run_parallel,
        side_by_side,
        write_csv,
    )
    from bt_companion.sim.faults import load_faults
    from bt_companion.sim.runner import run_episode
    from bt_companion.sim.scenario import load_scenario
    from bt_companion.tree.loader import load_tree

    if not 1 <= args.seeds <= 1000:
        raise UserError(f"--seeds must be in 1..1000, got {args.seeds}")
    if not 1 <= args.workers <= 256:
        raise UserError(f"--workers must be in 1..256, got {args.workers}")
    out = output_dir(args.out)
    config = load_run_config(args.config)
    faults = load_faults(args.faults) if args.faults else None
    scenarios = [load_scenario(s) for s in args.scenarios]  # every input checked before any episode runs
    methods = [load_tree(t).source.stem for t in args.trees]  # the method is the tree file's name (contract)
    if len(set(methods)) != len(methods):
        raise UserError(f"two trees share a file name: {methods}; rename one")
    picture = next((s.name for s in scenarios if s.name == PICTURE_SCENARIO), scenarios[0].name)
    csv_path = out / "results.csv"
    earlier = read_csv(csv_path) if csv_path.exists() else []
    done_before = {episode_key(r): r for r in earlier}
    faults_file = faults.source if faults is not None else None
    pictures: list[tuple[str, Path]] = []
    suffix = "_nogate" if args.no_gate else ""  # episodes without the gate are recorded apart
    jobs: list[dict] = []
    job_methods: list[str] = []
    results: list[dict] = []  # this run's episodes for the tables: the earlier rows kept, the new ones run
    for tree, method in zip(args.trees, methods, strict=True):
        for scenario_arg, scenario in zip(args.scenarios, scenarios, strict=True):
            for seed in range(args.seeds):
                job = {"scenario": scenario_arg, "tree": tree, "seed": seed, "perception": args.perception,
                       "config": config, "faults": faults, "gate": not args.no_gate}
                record = None
                if scenario.name == picture and seed == min(PICTURE_SEED, args.seeds - 1):
                    record = out / "episodes" / f"{method}_{scenario.name}_seed{seed}{suffix}"
                    pictures.append((method, record / "plot.png"))
                key = episode_key({"method": method, "scenario": scenario.name, "seed": seed,
                                   "perception": args.perception, "faults_file": faults_file,
                                   "gate": not args.no_gate})
                if key in done_before and (record is None or (record / "plot.png").exists()):
                    results.append(done_before[key])  # resumed: already in results.csv
                    continue
                if record is not None:
                    record.mkdir(parents=True, exist_ok=True)
                    job["record_dir"] = record
                jobs.append(job)
                job_methods.append(method)
    total = len(jobs)
    if done_before:
        print(f"resuming {csv_path}: {len(results)} of {len(results) + total} episodes already there",
              file=sys.stderr)
    done = [0]
    appender = CsvAppender(csv_path)

    def report(index: int, r: dict) -> None:
        done[0] += 1
        r["method"] = job_methods[index]
        appender.add(r)
        print(f"[{done[0]}/{total}] {r['method']} {r['scenario']} seed {r['seed']}: "
              f"success {r['success']} collision {r['collision']} CD {r['comfortable_distance_m']}",
              file=sys.stderr)

    try:
        if args.workers == 1:
            for index, job in enumerate(jobs):
                r = run_episode(**job)
                report(index, r)
                results.append(r)
        else:
            results += run_parallel(jobs, args.workers, report)
    finally:
        appender.close()
    # the file again in one piece: the earlier rows this run did not re-run, then this run's
    rerun = {episode_key(r) for r in results}
    write_csv(csv_path, [r for r in earlier if episode_key(r) not in rerun] + results)
    stats = aggregate(results)
    names = [s.name for s in scenarios]
    table = paper_layout(stats, methods, names)
    labels = labels_table(label_counts(results), stats, methods, names)
    picture_file = f"methods_{picture}{suffix}.png"
    side_by_side(out / picture_file, pictures)
    header = (f"perception: {args.perception}, seeds: {args.seeds}, offline reasoner unless --config says otherwise"
              + (f", faults: {args.faults}" if args.faults else "")
              + (", WITHOUT the command gate (sim only: the controllers alone)" if args.no_gate else ""))
    figure = f"![each method on {picture}, seed {PICTURE_SEED}]({picture_file})"
    (out / "results.md").write_text(f"{header}\n\n{table}\n\n{labels}\n\n{figure}\n", encoding="utf-8")
    plot_success(out / "success.png", stats, methods, names)
    print(table)
    print(labels)
    if args.json:
        print(json.dumps({f"{m}/{s}": vars(c) for (m, s), c in stats.items()}, indent=2))
    return 0
