"""``bt-companion bench``: run methods (trees) x scenarios x seeds; write results.csv, a table and a plot.

The table is the paper's layout (SR % / CR % / CD mean ± std per method and scenario), in
``results.md``; ``success.png`` draws the success rates. With ``--workers 1`` (the default)
episodes run one after another in this process (the py_trees blackboard is process-global);
with more, each episode runs in a process of its own, that many at a time. ``--faults FILE``
injects the same faults into every episode.
"""

from __future__ import annotations

import argparse
import json
import sys

from bt_companion.commands import output_dir
from bt_companion.config import load_run_config
from bt_companion.errors import UserError

PAPER_SCENARIOS = ("s1_baseline", "s2_obstacles", "s3_member_leaves", "s4_member_joins", "s5_formation_change")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("bench", help="methods x scenarios x seeds -> results.csv, results.md, success.png")
    parser.add_argument("--trees", nargs="+", default=["companion", "companion_fixed_cell", "follow_nearest"],
                        metavar="TREE", help="methods: tree files or installed tree names")
    parser.add_argument("--scenarios", nargs="+", default=list(PAPER_SCENARIOS), metavar="NAME|FILE",
                        help="scenarios (default: the paper's s1-s5)")
    parser.add_argument("--seeds", type=int, default=20, metavar="N", help="seeds 0..N-1 per cell (default 20)")
    parser.add_argument("--perception", choices=("lidar", "oracle"), default="oracle")
    parser.add_argument("--config", metavar="FILE", help="run configuration YAML (reasoner profiles)")
    parser.add_argument("--faults", metavar="FILE", help="inject a bt_companion.faults/1 file into every episode")
    parser.add_argument("--workers", type=int, default=1, metavar="N",
                        help="episodes at a time, each in its own process (default 1: in this process)")
    parser.add_argument("-o", "--out", required=True, metavar="DIR",
                        help="folder for results.csv, results.md, success.png")
    parser.add_argument("--json", action="store_true", help="also print the aggregated table as JSON")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from bt_companion.sim.bench import aggregate, markdown_table, plot_success, run_parallel, write_csv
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
    methods = [load_tree(t).name for t in args.trees]
    if len(set(methods)) != len(methods):
        raise UserError(f"two trees share a main tree name: {methods}; rename one")
    jobs: list[dict] = []
    job_methods: list[str] = []
    for tree, method in zip(args.trees, methods, strict=True):
        for scenario_arg in args.scenarios:
            for seed in range(args.seeds):
                jobs.append({"scenario": scenario_arg, "tree": tree, "seed": seed, "perception": args.perception,
                             "config": config, "faults": faults})
                job_methods.append(method)
    total = len(jobs)
    done = [0]

    def report(index: int, r: dict) -> None:
        done[0] += 1
        r["method"] = job_methods[index]
        print(f"[{done[0]}/{total}] {r['method']} {r['scenario']} seed {r['seed']}: "
              f"success {r['success']} collision {r['collision']} CD {r['comfortable_distance_m']}",
              file=sys.stderr)

    if args.workers == 1:
        results = []
        for index, job in enumerate(jobs):
            r = run_episode(**job)
            report(index, r)
            results.append(r)
    else:
        results = run_parallel(jobs, args.workers, report)
    stats = aggregate(results)
    names = [s.name for s in scenarios]
    table = markdown_table(stats, methods, names)
    write_csv(out / "results.csv", results)
    header = f"perception: {args.perception}, seeds: {args.seeds}" + (f", faults: {args.faults}" if args.faults else "")
    (out / "results.md").write_text(f"{header}\n\n{table}\n", encoding="utf-8")
    plot_success(out / "success.png", stats, methods, names)
    print(table)
    if args.json:
        print(json.dumps({f"{m}/{s}": vars(c) for (m, s), c in stats.items()}, indent=2))
    return 0
