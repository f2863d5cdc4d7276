"""``bt-companion bench``: run methods (trees) x scenarios x seeds [x sweeps]; write results.csv, the tables and plots.

By default every method (the companion, its ablations, the paper's baselines and
follow_nearest) on the paper's s1-s5, 20 seeds each, with LiDAR perception, as the paper's
robot sees. ``results.md`` has the paper's Tables I and II (SR % / CR % / CD mean ± std) with
the paper's own numbers under each of ours, and the failure labels per cell; ``success.png``
draws the success rates; ``methods_<scenario>.png`` puts each method's top-down plot of one
episode (s3, seed 0, when s3 is run) side by side, from episodes recorded under
``episodes/``. ``--faults FILE`` injects the same faults into every episode.

Sweeps: ``--sweep KEY=V1,V2,...`` (repeatable) or ``--sweep FILE.yaml`` runs every
combination of the values (the cartesian product), each over all methods, scenarios and
seeds. The keys (``group_size``, ``reasoner``, ``accuracy``, ``latency``) are a table in
``sim/bench.py`` (``SWEEP_KEYS``): each turns an episode's job into another (the scenario,
or the run config's ``vlm`` profile). Every row of results.csv carries the values as
``sweep_<key>`` columns; results.md has the paper's tables once per combination, a compact
method x value table for a one-key sweep, and ``sweep.png`` draws SR against the first key.

Execution: the episodes run in a local process pool, as many at a time as this process may
use CPUs (``--workers N`` to choose; each episode in a fresh process, because the py_trees
blackboard is process-global); ``--workers 1`` runs them one after another in this process;
``--ray auto|local|ADDRESS`` runs them as Ray tasks, on a cluster or a local Ray. An episode
that raises (a bug, not bad input) is a row with ``success`` false and the exception in
``error``, and the bench goes on; bad input (a UserError) stops it before anything runs.
Progress goes to stderr (a bar with the rate and ETA on a terminal; a line an episode in a
log, or with ``-v``); stdout has the tables only.

The bench resumes: each episode's row is appended to ``results.csv`` as it finishes, and
episodes already there (same method, scenario, seed, perception, faults file, gate and
sweep values) are not run again, so a stopped bench picks up where it stopped and a new
method, more seeds or another sweep value add to the same tables. Episodes that crashed are
run again.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import itertools
import json
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from bt_companion.commands import available_cpus, output_dir
from bt_companion.config import load_run_config
from bt_companion.errors import UserError
from bt_companion.sim.bench import DEFAULT_METHODS, PAPER_SCENARIOS, SWEEP_KEYS

#: The episode whose top-down plots are put side by side, one a method (the paper's Fig. 4 scenario).
PICTURE_SCENARIO, PICTURE_SEED = "s3_member_leaves", 0
#: Sweep keys that change the run config's reasoner profile: checked once a combination at start.
REASONER_KEYS = ("reasoner", "accuracy", "latency")


def register(subparsers: argparse._SubParsersAction) -> None:
    keys = "; ".join(f"{k}: {entry.help}" for k, entry in SWEEP_KEYS.items())
    parser = subparsers.add_parser(
        "bench", help="methods x scenarios x seeds [x sweeps] -> results.csv, results.md, success.png",
        description="Run methods x scenarios x seeds (x every combination of the sweeps) in the sim; "
                    "resumable from DIR/results.csv.")
    parser.add_argument("--trees", nargs="+", default=list(DEFAULT_METHODS),
                        metavar="TREE", help="methods: tree files or installed tree names; a method's name is "
                                             "its tree file's name (default: all nine)")
    parser.add_argument("--scenarios", nargs="+", default=None, metavar="NAME|FILE",
                        help="scenarios (default: the paper's s1-s5; not with --sweep group_size)")
    parser.add_argument("--seeds", type=int, default=20, metavar="N", help="seeds 0..N-1 per cell (default 20)")
    parser.add_argument("--perception", choices=("lidar", "oracle"), default="lidar",
                        help="lidar: the detector and tracker on simulated scans (default); oracle: true tracks")
    parser.add_argument("--config", metavar="FILE", help="run configuration YAML (reasoner profiles)")
    parser.add_argument("--faults", metavar="FILE", help="inject a bt_companion.faults/1 file into every episode")
    parser.add_argument("--no-gate", action="store_true",
                        help="sim only: run without the robot's command gate, to measure a controller alone "
                             "(the ablation without the CBF); a robot always keeps its gate")
    parser.add_argument("--sweep", action="append", default=[], metavar="KEY=V1,V2,...|FILE.yaml",
                        help="run every combination of these values (repeatable: the cartesian product), or of a "
                             f"bt_companion.sweep/1 file's 'sweep: {{KEY: [V1, ...]}}'. Keys: {keys}")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="episodes at a time, each in a process of its own (default: the CPUs this process "
                             "may use, at most one an episode; 1: one after another in this process; with --ray "
                             "auto|local: the CPUs of a local Ray)")
    parser.add_argument("--ray", metavar="auto|local|ADDRESS",
                        help="run the episodes as Ray tasks (one CPU each): auto connects to a running cluster "
                             "(RAY_ADDRESS or `ray start` on this machine) or else starts a local one; local "
                             "always starts one; ADDRESS is a cluster's (ray://HOST:10001). Needs "
                             "pip install 'bt-companion[cluster]'")
    parser.add_argument("-o", "--out", required=True, metavar="DIR",
                        help="folder for results.csv, results.md, methods_*.png, episodes/, and success.png "
                             "(without a sweep) or sweep.png (with one)")
    parser.add_argument("--json", action="store_true", help="also print the aggregated table as JSON")
    parser.set_defaults(func=run)


def _duration(seconds: float) -> str:
    """``1h02m``, ``3m20s``, ``45s``: an ETA in a log line."""
    s = max(0, round(seconds))
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    return f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"


class Progress:
    """Episodes done / total, episodes a minute and the ETA, on stderr.

    On a terminal: a tqdm bar (one line, redrawn). In a log (stderr not a terminal), with
    ``-v``, or without tqdm: a line an episode with the same numbers, so a log stays readable
    and says how far it got. Nothing goes to stdout, which has the tables only.
    """

    def __init__(self, total: int, verbose: bool, stream: TextIO | None = None) -> None:
        self.total, self.done = total, 0
        self.stream = stream if stream is not None else sys.stderr
        self.start = time.monotonic()
        self.bar: Any = None
        tty = bool(getattr(self.stream, "isatty", lambda: False)())
        if tty and total:
            try:
                tqdm: Any = importlib.import_module("tqdm").tqdm  # no stubs; optional at run time
            except ImportError:
                tqdm = None
            if tqdm is not None:
                self.bar = tqdm(total=total, file=self.stream, unit="ep", dynamic_ncols=True,
                                bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}{postfix}]")
        self.lines = verbose or self.bar is None

    def per_minute(self) -> float:
        elapsed = time.monotonic() - self.start
        return 60.0 * self.done / elapsed if elapsed > 0 else 0.0

    def update(self, text: str) -> None:
        """One more episode finished; ``text`` says which and how it went."""
        self.done += 1
        rate = self.per_minute()
        if self.bar is not None:
            self.bar.set_postfix_str(f"{rate:.1f} ep/min", refresh=False)
            self.bar.update(1)
        if self.lines:
            eta = _duration(60.0 * (self.total - self.done) / rate) if rate > 0 else "?"
            line = f"[{self.done}/{self.total}] {text} ({rate:.1f} ep/min, ETA {eta})"
            if self.bar is not None:
                self.bar.write(line, file=self.stream)
            else:
                print(line, file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _path_part(combination: dict[str, Any]) -> str:
    """A combination as a file-name suffix: ``_group_size5_reasonergpt-4.1``."""
    return "".join(f"_{k}{re.sub(r'[^A-Za-z0-9_.-]', '-', str(v))}" for k, v in combination.items())


def _in_combination(row: dict[str, Any], combination: dict[str, Any]) -> bool:
    from bt_companion.sim.bench import SWEEP_PREFIX

    return all(str(row.get(f"{SWEEP_PREFIX}{k}", "")) == str(v) for k, v in combination.items())


@dataclass
class _Plan:
    """What a bench run will do, worked out (and every input checked) before any episode runs."""

    out: Path
    methods: list[str]
    sweep: Any  # sim.bench.Sweep
    combinations: list[dict[str, Any]]
    csv_path: Path
    earlier: list[dict[str, Any]]  # the rows results.csv had
    jobs: list[dict[str, Any]] = field(default_factory=list)
    metas: list[dict[str, Any]] = field(default_factory=list)  # a job's row besides its metrics: method, sweep values
    results: list[dict[str, Any]] = field(default_factory=list)  # rows kept from results.csv (resumed)
    combo_scenarios: list[list[str]] = field(default_factory=list)  # the scenarios of each combination
    pictures: list[tuple[str, Path]] = field(default_factory=list)  # (method, its recorded plot)
    picture: str = ""  # the scenario whose plots go side by side
    retried: int = 0  # crashed rows run again


def _check_args(args: argparse.Namespace) -> None:
    from bt_companion.sim.bench import RAY_HINT

    if not 1 <= args.seeds <= 1000:
        raise UserError(f"--seeds must be in 1..1000, got {args.seeds}")
    if args.workers is not None and not 1 <= args.workers <= 256:
        raise UserError(f"--workers must be in 1..256, got {args.workers}")
    if args.ray is not None:
        if not args.ray.strip():
            raise UserError("--ray needs auto, local or a cluster's address")
        if importlib.util.find_spec("ray") is None:
            raise UserError(f"--ray needs Ray, which is not installed: {RAY_HINT}")


def _plan(args: argparse.Namespace) -> _Plan:
    """Every episode of methods x scenarios x seeds x sweep combinations, less those results.csv has."""
    from bt_companion.reasoning.profiles import resolve_profile
    from bt_companion.sim.bench import crashed, episode_key, parse_sweeps, read_csv, sweep_columns, sweep_label
    from bt_companion.sim.faults import load_faults
    from bt_companion.sim.scenario import Scenario, load_scenario
    from bt_companion.tree.loader import load_tree

    _check_args(args)
    sweep = parse_sweeps(args.sweep)
    if "group_size" in sweep.values and args.scenarios is not None:
        raise UserError("--scenarios cannot be given with --sweep group_size: each group size is its scenario "
                        "group_size_N; drop one of them")
    out = output_dir(args.out)
    config = load_run_config(args.config)
    faults = load_faults(args.faults) if args.faults else None
    scenario_args: list[str | None] = (
        [None] if "group_size" in sweep.values else list(args.scenarios or PAPER_SCENARIOS))  # None: the sweep's
    methods = [load_tree(t).source.stem for t in args.trees]  # the method is the tree file's name (contract)
    if len(set(methods)) != len(methods):
        raise UserError(f"two trees share a file name: {methods}; rename one")
    csv_path = out / "results.csv"
    plan = _Plan(out=out, methods=methods, sweep=sweep, combinations=sweep.combinations(), csv_path=csv_path,
                 earlier=read_csv(csv_path) if csv_path.exists() else [])
    loaded: dict[str, Scenario] = {}

    def scenario_of(name: str) -> Scenario:
        if name not in loaded:
            loaded[name] = load_scenario(name)
        return loaded[name]

    done_before = {episode_key(r): r for r in plan.earlier}
    faults_file = faults.source if faults is not None else None
    suffix = "_nogate" if args.no_gate else ""  # episodes without the gate are recorded apart
    # the picture: s3 seed 0 of each method when s3 is run, else the first scenario; of the first combination
    first = [scenario_of(sweep.apply({"scenario": a, "config": config}, plan.combinations[0])["scenario"]).name
             for a in scenario_args]
    plan.picture = PICTURE_SCENARIO if PICTURE_SCENARIO in first else first[0]
    for ci, combination in enumerate(plan.combinations):
        if any(k in combination for k in REASONER_KEYS):
            try:  # the profile a combination makes, checked as the episode would, once
                resolve_profile(sweep.apply({"config": config}, combination)["config"], "vlm")
            except UserError as exc:
                raise UserError(f"--sweep {sweep_label(combination)}: {exc}") from None
        names: list[str] = []
        for (tree, method), scenario_arg, seed in itertools.product(
                zip(args.trees, methods, strict=True), scenario_args, range(args.seeds)):
            job = sweep.apply({"scenario": scenario_arg, "tree": tree, "seed": seed, "perception": args.perception,
                               "config": config, "faults": faults, "gate": not args.no_gate}, combination)
            scenario = scenario_of(job["scenario"])
            if scenario.name not in names:
                names.append(scenario.name)
            meta = {"method": method, "scenario": scenario.name, "seed": seed, "perception": args.perception,
                    "faults_file": faults_file, "gate": not args.no_gate, **sweep_columns(combination)}
            record = None
            if ci == 0 and scenario.name == plan.picture and seed == min(PICTURE_SEED, args.seeds - 1):
                record = out / "episodes" / f"{method}_{scenario.name}_seed{seed}{_path_part(combination)}{suffix}"
                plan.pictures.append((method, record / "plot.png"))
            before = done_before.get(episode_key(meta))
            if before is not None and crashed(before):
                plan.retried += 1  # a crash is not a result of the method: run it again
            elif before is not None and (record is None or (record / "plot.png").exists()):
                plan.results.append(before)  # resumed: already in results.csv
                continue
            if record is not None:
                record.mkdir(parents=True, exist_ok=True)
                job["record_dir"] = record
            plan.jobs.append(job)
            plan.metas.append(meta)
        plan.combo_scenarios.append(names)
    return plan


def _execute(plan: _Plan, args: argparse.Namespace) -> None:
    """Run the plan's jobs (pool or Ray), appending each row to results.csv as it finishes."""
    from bt_companion.sim.bench import (
        SWEEP_PREFIX,
        CsvAppender,
        crashed,
        csv_fields,
        episode_key,
        run_jobs,
        sweep_label,
        write_csv,
    )

    total = len(plan.jobs)
    if plan.earlier:
        print(f"resuming {plan.csv_path}: {len(plan.results)} of {len(plan.results) + total} episodes already there"
              + (f" ({plan.retried} that crashed run again)" if plan.retried else ""), file=sys.stderr)
    workers = min(args.workers or available_cpus(), max(1, total))
    if total:
        how = (f"Ray ({args.ray})" if args.ray is not None else
               f"{workers} worker processes" if workers > 1 else "this process, one after another")
        print(f"running {total} episodes in {how}", file=sys.stderr)
    keys = plan.sweep.keys
    swept = [f"{SWEEP_PREFIX}{k}" for k in keys]
    fields = csv_fields([*[c for c in (plan.earlier[0] if plan.earlier else {}) if c.startswith(SWEEP_PREFIX)],
                         *swept])
    appender = CsvAppender(plan.csv_path, fields)
    progress = Progress(total, verbose=args.verbose > 0)
    new: dict[int, dict[str, Any]] = {}

    def report(index: int, r: dict[str, Any]) -> None:
        r.update(plan.metas[index])  # the identity as the bench knows it (a crashed episode's row has only this)
        new[index] = r
        appender.add(r)
        combo = {k: r[f"{SWEEP_PREFIX}{k}"] for k in keys}
        where = f"{r['method']} {r['scenario']} seed {r['seed']}" + (f" ({sweep_label(combo)})" if combo else "")
        outcome = (f"CRASHED {r['error']}" if crashed(r) else
                   f"success {r['success']} collision {r['collision']} CD {r['comfortable_distance_m']}")
        progress.update(f"{where}: {outcome}")

    try:
        run_jobs(plan.jobs, workers, report, ray_address=args.ray)
    finally:
        progress.close()
        appender.close()
    plan.results += [new[i] for i in sorted(new)]
    # the file again in one piece: the earlier rows this run did not re-run, then this run's
    rerun = {episode_key(r) for r in plan.results}
    write_csv(plan.csv_path, [r for r in plan.earlier if episode_key(r) not in rerun] + plan.results, fields)


def _write_report(plan: _Plan, args: argparse.Namespace) -> str:
    """results.md, the plots and the JSON (with --json); returns the tables printed on stdout."""
    from bt_companion.sim.bench import (
        aggregate,
        crashed,
        label_counts,
        labels_table,
        paper_layout,
        plot_success,
        plot_sweep,
        side_by_side,
        sweep_label,
        sweep_table,
    )

    sweep, methods, results, out = plan.sweep, plan.methods, plan.results, plan.out
    header = (f"perception: {args.perception}, seeds: {args.seeds}, offline reasoner unless --config "
              + ("or a sweep " if sweep.keys else "") + "says otherwise"
              + (f", faults: {args.faults}" if args.faults else "")
              + (", WITHOUT the command gate (sim only: the controllers alone)" if args.no_gate else ""))
    if sweep.keys:
        header += ", sweep: " + "; ".join(f"{k} = {', '.join(map(str, v))}" for k, v in sweep.values.items())
    n_crashed = sum(crashed(r) for r in results)
    if n_crashed:
        header += (f"\n\n**{n_crashed} episode(s) crashed**: counted as failures; the exception is in results.csv's "
                   "`error` column")
    picture_file = f"methods_{plan.picture}{'_nogate' if args.no_gate else ''}.png"
    drawn = [(m, p) for m, p in plan.pictures if p.exists()]  # a remote Ray node's recording may not be here
    side_by_side(out / picture_file, drawn)
    figure = (f"![each method on {plan.picture}, seed {PICTURE_SEED}]({picture_file})" if drawn else "")
    if not sweep.keys:
        stats = aggregate(results)
        names = plan.combo_scenarios[0]
        table = paper_layout(stats, methods, names)
        labels = labels_table(label_counts(results), stats, methods, names)
        (out / "results.md").write_text(f"{header}\n\n{table}\n\n{labels}\n\n{figure}\n", encoding="utf-8")
        plot_success(out / "success.png", stats, methods, names)
        printed = f"{table}\n{labels}"
        as_json = {f"{m}/{s}": vars(c) for (m, s), c in stats.items()}
    else:
        blocks: list[str] = []
        as_json = {}
        for combination, names in zip(plan.combinations, plan.combo_scenarios, strict=True):
            rows = [r for r in results if _in_combination(r, combination)]
            cstats = aggregate(rows)
            label = sweep_label(combination)
            blocks.append(f"## {label}\n\n{paper_layout(cstats, methods, names)}\n\n"
                          f"{labels_table(label_counts(rows), cstats, methods, names)}")
            as_json.update({f"{m}/{s}/{label}": vars(c) for (m, s), c in cstats.items()})
        if len(sweep.keys) == 1:
            key = sweep.keys[0]
            blocks.insert(0, sweep_table(results, methods, key, sweep.values[key]))
        printed = "\n\n".join(blocks)
        plot_sweep(out / "sweep.png", results, methods, sweep)
        figures = f"![SR against {sweep.keys[0]}](sweep.png)" + (f"\n\n{figure}" if figure else "")
        (out / "results.md").write_text(f"{header}\n\n{printed}\n\n{figures}\n", encoding="utf-8")
    if args.json:
        printed += "\n" + json.dumps(as_json, indent=2)
    return printed


def run(args: argparse.Namespace) -> int:
    from bt_companion.sim.bench import crashed

    plan = _plan(args)  # every input is checked before any episode runs
    total = len(plan.jobs)
    t0 = time.monotonic()
    _execute(plan, args)
    print(_write_report(plan, args))
    elapsed = time.monotonic() - t0
    n_crashed = sum(crashed(r) for r in plan.results)
    print(f"bench: {len(plan.results)} episodes ({total} run now in {_duration(elapsed)}, "
          f"{len(plan.results) - total} from results.csv), {n_crashed} crashed"
          + (" (see the error column of results.csv)" if n_crashed else ""), file=sys.stderr)
    return 0
