"""Methods x scenarios x seeds: the paper's results table, from episode results.

Aggregation is kept apart from running so that it can be tested on hand-made results and
re-run on a saved ``results.csv``. The table is the paper's layout (Table I): one row a
method (tree), one column a scenario, each cell ``SR / CR / CD mean ± std`` where SR and CR
are percentages of episodes and CD is the comfortable distance in metres.
"""

from __future__ import annotations

import csv
import itertools
import math
import multiprocessing
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bt_companion.sim.metrics import FAILURE_LABELS
from bt_companion.sim.simulated_vlm import PRESETS

#: Columns of results.csv: the episode's identity, then the contract's metrics; ``error`` (last) is
#: empty unless the episode crashed. A sweep adds a ``sweep_<key>`` column a key (``csv_fields``).
CSV_FIELDS = ("method", "scenario", "seed", "perception", "success", "collision", "comfortable_distance_m",
              "min_member_distance_m", "intimate_intrusion_s", "lag_max_s", "group_id_accuracy",
              "membership_change_delay_s", "reasoner_calls", "reasoner_latency_s", "fallback_s",
              "tick_ms_p50", "tick_ms_p95", "real_time_factor", "min_person_distance_m", "stranger_intrusion_s",
              "collisions_moving", "collisions_at_rest", "gate_interventions", "failure_labels", "stale_stop_s",
              "command_limit_violations", "faults_file", "newcomers_excluded", "gate", "vlm_steered_frac", "tree",
              "error")
#: The prefix of a sweep value's column: ``sweep_group_size``, ``sweep_reasoner``, ...
SWEEP_PREFIX = "sweep_"


def csv_fields(sweep_columns: Iterable[str] = ()) -> tuple[str, ...]:
    """results.csv's columns with these ``sweep_*`` columns after the episode's identity (``perception``)."""
    extra = tuple(c for c in dict.fromkeys(sweep_columns) if c not in CSV_FIELDS)
    at = CSV_FIELDS.index("perception") + 1
    return (*CSV_FIELDS[:at], *extra, *CSV_FIELDS[at:])


@dataclass(frozen=True)
class CellStats:
    """One method on one scenario over its seeds."""

    episodes: int
    success_pct: float
    collision_pct: float
    cd_mean_m: float
    cd_std_m: float

    def text(self) -> str:
        cd = "n/a" if math.isnan(self.cd_mean_m) else f"{self.cd_mean_m:.2f} ± {self.cd_std_m:.2f}"
        return f"{self.success_pct:.0f} / {self.collision_pct:.0f} / {cd}"


def aggregate(results: Iterable[dict[str, Any]]) -> dict[tuple[str, str], CellStats]:
    """(method, scenario) -> SR %, CR %, CD mean and std (population std over seeds)."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in results:
        groups.setdefault((str(r["method"]), str(r["scenario"])), []).append(r)
    out: dict[tuple[str, str], CellStats] = {}
    for key, rows in groups.items():
        cds = np.array([float(r["comfortable_distance_m"]) for r in rows
                        if r.get("comfortable_distance_m") not in (None, "")], dtype=float)
        out[key] = CellStats(
            episodes=len(rows),
            success_pct=100.0 * sum(_truthy(r["success"]) for r in rows) / len(rows),
            collision_pct=100.0 * sum(_truthy(r["collision"]) for r in rows) / len(rows),
            cd_mean_m=float(cds.mean()) if cds.size else math.nan,
            cd_std_m=float(cds.std()) if cds.size else math.nan,
        )
    return out


def _truthy(value: Any) -> bool:
    return value is True or str(value).lower() == "true"


def markdown_table(stats: dict[tuple[str, str], CellStats], methods: Sequence[str], scenarios: Sequence[str]) -> str:
    head = "| method | " + " | ".join(scenarios) + " |"
    rule = "|---|" + "---|" * len(scenarios)
    lines = [head, rule]
    for m in methods:
        cells = [stats[(m, s)].text() if (m, s) in stats else "-" for s in scenarios]
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return "\n".join([*lines, "", "Each cell: SR % / CR % / CD m (mean ± std over seeds)."])


def write_csv(path: Path, results: Iterable[dict[str, Any]], fields: Sequence[str] = CSV_FIELDS) -> None:
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(fields), extrasaction="ignore")
        writer.writeheader()
        for r in results:
            writer.writerow({k: _cell(r.get(k)) for k in fields})


#: What makes two episodes the same episode, for resuming a bench: a results.csv row with this key is not re-run.
#: Every non-empty ``sweep_*`` value is part of the key too (``episode_key``).
RESUME_KEY = ("method", "scenario", "seed", "perception", "faults_file", "gate")
#: Key columns an older results.csv may lack, and the value they stood for then.
_KEY_DEFAULTS = {"gate": "True"}


def episode_key(row: dict[str, Any]) -> tuple[str, ...]:
    """An episode's identity as text, equal for a fresh result and its row read back from results.csv.

    The sweep values are in it as ``sweep_key=value``, only those that are set: a row of a bench
    without sweeps (or of an older results.csv, without the columns) has none, so it is the same
    episode as before sweeps existed, and ``group_size=5`` is never mistaken for no sweep.
    """
    base = tuple(_KEY_DEFAULTS.get(k, "") if row.get(k) in (None, "") else str(row.get(k)) for k in RESUME_KEY)
    swept = tuple(sorted(f"{k}={v}" for k, v in row.items()
                         if isinstance(k, str) and k.startswith(SWEEP_PREFIX) and v not in (None, "")))
    return base + swept


def crashed(row: dict[str, Any]) -> bool:
    """Whether a result (fresh or read back) is an episode that raised instead of finishing."""
    return row.get("error") not in (None, "")


def read_csv(path: Path) -> list[dict[str, Any]]:
    """The rows of an earlier bench's results.csv, to resume it; a file that is not one is an error.

    Rows come back as text (``failure_labels`` as ``a;b``), which ``aggregate`` and
    ``label_counts`` take as they take fresh results. A row that lacks a key column or has
    a seed that is not a number is an error naming the line, so a resumed bench never
    silently re-runs or drops episodes because their rows were damaged.
    """
    from bt_companion.errors import UserError

    try:
        with path.open(newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            missing = [k for k in RESUME_KEY if k not in (reader.fieldnames or []) and k not in _KEY_DEFAULTS]
            if missing:
                raise UserError(f"{path}:1: not a bench results.csv (no column {', '.join(missing)}); "
                                f"use another -o folder or remove the file")
            rows = []
            for row in reader:
                if None in row or not str(row.get("seed", "")).isdigit() or not row.get("method"):
                    raise UserError(f"{path}:{reader.line_num}: damaged row (seed {row.get('seed')!r}, "
                                    f"method {row.get('method')!r}); fix or remove it to resume")
                rows.append(dict(row))
            return rows
    except UnicodeDecodeError as exc:
        raise UserError(f"{path}: not a text results.csv ({exc.reason})") from None


class CsvAppender:
    """results.csv written a row at a time as episodes finish, so a bench that stops can be resumed.

    A file whose header is not ``fields`` (written before a sweep added its columns, or by an
    older version with fewer metrics) is first rewritten under ``fields``, its rows kept: rows
    appended under another header would land in the wrong columns.
    """

    def __init__(self, path: Path, fields: Sequence[str] = CSV_FIELDS) -> None:
        self._fields = list(fields)
        if path.exists() and path.stat().st_size > 0:
            with path.open(newline="", encoding="utf-8") as f:
                reader = csv.DictReader(f)
                if list(reader.fieldnames or []) != self._fields:
                    write_csv(path, [dict(r) for r in reader], self._fields)
        new = not path.exists() or path.stat().st_size == 0
        self._file = path.open("a", newline="", encoding="utf-8")
        self._writer = csv.DictWriter(self._file, fieldnames=self._fields, extrasaction="ignore")
        if new:
            self._writer.writeheader()
            self._file.flush()

    def add(self, result: dict[str, Any]) -> None:
        self._writer.writerow({k: _cell(result.get(k)) for k in self._fields})
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def _cell(value: Any) -> Any:
    """A CSV cell: a list (``failure_labels``) as ``a;b``."""
    return ";".join(map(str, value)) if isinstance(value, (list, tuple)) else value


#: The longest ``error`` kept: the exception's type and message, enough to find the bug.
MAX_ERROR_CHARS = 500


def crash_result(kwargs: dict[str, Any], exc: BaseException) -> dict[str, Any]:
    """The row of an episode that raised: a failure (no success, no collision) with the error in one line.

    The identity comes from the job, so the row resumes and aggregates like any other; the
    metrics are left empty rather than made up.
    """
    scenario = kwargs.get("scenario")
    faults = kwargs.get("faults")
    message = " ".join(f"{type(exc).__name__}: {exc}".split())
    if len(message) > MAX_ERROR_CHARS:
        message = message[:MAX_ERROR_CHARS - 3] + "..."
    return {"success": False, "collision": False, "seed": kwargs.get("seed"),
            "scenario": getattr(scenario, "name", scenario), "tree": str(kwargs.get("tree")),
            "perception": kwargs.get("perception", "oracle"), "gate": kwargs.get("gate", True),
            "faults_file": getattr(faults, "source", faults), "failure_labels": [], "error": message}


def _run_job(job: tuple[int, dict[str, Any], bool]) -> tuple[int, dict[str, Any]]:
    """One episode of a bench, in whichever process runs it (this one, a pool's, a Ray worker)."""
    from bt_companion.errors import UserError
    from bt_companion.reasoning.profiles import default_notice_given
    from bt_companion.sim.runner import run_episode

    default_notice_given()  # the bench's header says which reasoner runs without a config
    index, kwargs, catch = job
    if not catch:
        return index, run_episode(**kwargs)
    try:
        return index, run_episode(**kwargs)
    except UserError:
        raise
    except Exception as exc:  # an episode that crashed is a result (a failure), not the end of the sweep
        return index, crash_result(kwargs, exc)


def run_parallel(jobs: Sequence[dict[str, Any]], workers: int,
                 on_result: Callable[[int, dict[str, Any]], None] | None = None,
                 catch: bool = False) -> list[dict[str, Any]]:
    """``run_episode(**job)`` for each job, each in a process of its own, ``workers`` at a time.

    A process an episode, because py_trees' blackboard is process-global and because a
    reasoner thread that hangs must not outlive its episode in a process that runs more.
    Processes fork from a forkserver that has imported the runner (and so torch and
    pybullet) but run nothing, so an episode starts in well under a second and inherits no
    thread pool. ``on_result(index, result)`` is called as each finishes; the results come
    back in job order. An error in an episode (a UserError, say) is raised here; with ``catch``
    an episode that raised anything but a UserError is a result with ``success`` false and
    ``error`` (the exception in one line, ``crash_result``).
    """
    if not jobs:
        return []
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["bt_companion.sim.runner"])
    out: list[dict[str, Any] | None] = [None] * len(jobs)
    with ctx.Pool(processes=max(1, min(workers, len(jobs))), maxtasksperchild=1) as pool:
        for index, result in pool.imap_unordered(_run_job, [(i, job, catch) for i, job in enumerate(jobs)]):
            out[index] = result
            if on_result is not None:
                on_result(index, result)
    return [r for r in out if r is not None]


def run_serial(jobs: Sequence[dict[str, Any]], on_result: Callable[[int, dict[str, Any]], None] | None = None,
               catch: bool = False) -> list[dict[str, Any]]:
    """The jobs one after another in this process (``--workers 1``): no process to start, easy to debug."""
    out = []
    for i, job in enumerate(jobs):
        _, result = _run_job((i, job, catch))
        if on_result is not None:
            on_result(i, result)
        out.append(result)
    return out


#: What ``pip`` needs for ``--ray``; the one line a bench without Ray says.
RAY_HINT = "pip install 'bt-companion[cluster]'"


def run_ray(jobs: Sequence[dict[str, Any]], address: str, workers: int,
            on_result: Callable[[int, dict[str, Any]], None] | None = None,
            catch: bool = False) -> list[dict[str, Any]]:
    """The jobs as Ray tasks, one task an episode (``num_cpus=1``), collected as they finish.

    ``address``: ``auto`` connects to a running cluster (``RAY_ADDRESS``, or the one started on
    this machine by ``ray start``) and else starts a local one with ``workers`` CPUs; ``local``
    always starts a local one; anything else is a cluster's address (``ray://host:10001`` or
    ``host:6379``). When Ray is already initialised in this process (a test, a notebook) that
    session is used and left running; a session started here is shut down before returning.
    Each task runs in a fresh worker process (``max_calls=1``) for the reason ``run_parallel``
    gives, so the same seeds give the same results as the local pool. The nodes must have
    bt_companion installed (tasks name ``bt_companion.sim.bench._run_job``) and see the same
    tree, scenario and output paths (a shared filesystem for ``record_dir``). Ray is imported
    here only: it is an optional extra. A worker that dies (out of memory, a segfault) is a
    crashed episode when ``catch``, as an exception is.
    """
    import importlib
    import logging

    from bt_companion.errors import UserError

    if not jobs:
        return []
    try:
        ray: Any = importlib.import_module("ray")
    except ImportError:
        raise UserError(f"--ray needs Ray, which is not installed: {RAY_HINT}") from None
    started = False
    if not ray.is_initialized():
        local = {"num_cpus": max(1, workers), "include_dashboard": False}
        common = {"log_to_driver": False, "logging_level": logging.WARNING}
        try:
            if address == "local":
                ray.init(**local, **common)
            elif address == "auto":
                try:
                    ray.init(address="auto", **common)
                except ConnectionError:  # no cluster running: start one here (ray.init's own "auto" raises)
                    ray.init(**local, **common)
            else:
                ray.init(address=address, **common)
        except (ConnectionError, ValueError, RuntimeError, TimeoutError) as exc:
            raise UserError(f"--ray {address}: cannot connect: {' '.join(str(exc).split())[:300]}") from None
        started = True
    try:
        task = ray.remote(num_cpus=1, max_calls=1)(_run_job)
        pending = {task.remote((i, job, catch)): i for i, job in enumerate(jobs)}
        out: list[dict[str, Any] | None] = [None] * len(jobs)
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                i = pending.pop(ref)
                try:
                    _, result = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:  # the task raised: its own exception, not Ray's wrapper
                    cause = getattr(exc, "cause", None)
                    if isinstance(cause, UserError):
                        raise UserError(str(cause)) from None
                    if not catch:
                        raise
                    result = crash_result(jobs[i], cause if isinstance(cause, BaseException) else exc)
                except ray.exceptions.RayError as exc:  # the worker or its node died
                    if not catch:
                        raise
                    result = crash_result(jobs[i], exc)
                out[i] = result
                if on_result is not None:
                    on_result(i, result)
        return [r for r in out if r is not None]
    finally:
        if started:
            ray.shutdown()


def run_jobs(jobs: Sequence[dict[str, Any]], workers: int,
             on_result: Callable[[int, dict[str, Any]], None] | None = None,
             ray_address: str | None = None) -> list[dict[str, Any]]:
    """A bench's episodes: in Ray when ``ray_address``, else a local pool, else (``workers`` 1) here.

    Crashes are always caught (``crash_result``) and a UserError always stops the bench, in
    every mode alike; ``on_result(index, result)`` is called as each episode finishes, and the
    results come back in job order.
    """
    if ray_address is not None:
        return run_ray(jobs, ray_address, workers, on_result, catch=True)
    if workers <= 1 or len(jobs) <= 1:
        return run_serial(jobs, on_result, catch=True)
    return run_parallel(jobs, workers, on_result, catch=True)


#: Every method ``bench`` runs by default: the companion, its ablations, the paper's baselines and ours.
DEFAULT_METHODS = ("companion", "companion_fixed_cell", "companion_no_group_detection", "companion_no_space",
                   "companion_no_cbf", "mppi_follow", "esfm", "pp", "follow_nearest")
#: The paper's scenarios, in its column order.
PAPER_SCENARIOS = ("s1_baseline", "s2_obstacles", "s3_member_leaves", "s4_member_joins", "s5_formation_change")


@dataclass(frozen=True)
class PaperRow:
    """One row of the paper's tables: its name there and (SR %, CR %, CD mean, CD std) per scenario."""

    label: str
    cells: tuple[tuple[float, float, float, float], ...]

    def text(self, scenario: str) -> str:
        if scenario not in PAPER_SCENARIOS:
            return "-"
        sr, cr, cd, sd = self.cells[PAPER_SCENARIOS.index(scenario)]
        return f"{sr:.0f} / {cr:.0f} / {cd:.2f} ± {sd:.2f}"


#: Vu & Liu, Table I (comparison) and Table II (ablation), 20 runs a cell, keyed by our method
#: (tree) name. The paper's CD is the mean robot-member distance, as ours.
PAPER_ROWS: dict[str, PaperRow] = {
    "mppi_follow": PaperRow("MPPI", ((100, 0, 0.75, 0.07), (20, 80, 0.51, 0.14), (0, 0, 2.31, 0.12),
                                     (50, 40, 0.59, 0.16), (30, 70, 0.41, 0.13))),
    "esfm": PaperRow("ESFM", ((100, 0, 0.81, 0.13), (30, 60, 0.62, 0.17), (10, 0, 2.97, 0.27),
                              (35, 60, 0.52, 0.15), (0, 85, 0.45, 0.07))),
    "pp": PaperRow("PP", ((100, 0, 1.34, 0.27), (75, 10, 1.71, 0.35), (55, 0, 1.67, 0.23),
                          (60, 35, 1.03, 0.25), (65, 30, 1.34, 0.21))),
    "companion": PaperRow("Proposed", ((100, 0, 1.10, 0.04), (80, 10, 1.05, 0.06), (90, 0, 1.07, 0.09),
                                       (85, 0, 1.03, 0.07), (95, 5, 0.87, 0.11))),
    "companion_no_group_detection": PaperRow("w/o VLM group detection", (
        (100, 0, 1.07, 0.07), (80, 0, 1.10, 0.09), (30, 20, 2.10, 0.14), (85, 10, 1.11, 0.09), (90, 10, 1.06, 0.06))),
    "companion_fixed_cell": PaperRow("w/o VLM for companion", (
        (100, 0, 1.03, 0.09), (20, 80, 1.07, 0.06), (0, 0, 2.51, 0.17), (60, 40, 1.06, 0.06), (0, 0, 1.20, 0.09))),
    "companion_no_space": PaperRow("w/o interactive space", (
        (10, 60, 2.09, 0.13), (0, 100, 2.20, 0.19), (0, 100, 1.76, 0.13), (0, 100, 3.50, 0.34), (0, 100, 1.48, 0.11))),
}
#: The paper's two tables: (title, the methods in its row order).
PAPER_TABLES = (
    ("Table I: comparison with the baselines", ("mppi_follow", "esfm", "pp", "companion")),
    ("Table II: ablations", ("companion", "companion_no_group_detection", "companion_fixed_cell",
                             "companion_no_space", "companion_no_cbf")),
)


def paper_layout(stats: dict[tuple[str, str], CellStats], methods: Sequence[str], scenarios: Sequence[str]) -> str:
    """results.md's tables: the paper's Tables I and II with its numbers under ours, then the rest.

    A method of ours sits in the table the paper has it in, with the paper's row right under it
    ("paper: NAME"), so each cell can be read against its counterpart; methods that are in
    neither table (follow_nearest, your own trees) come in a last table of their own.
    """
    blocks: list[str] = []
    placed: set[str] = set()
    for title, rows in PAPER_TABLES:
        present = [m for m in rows if m in methods]
        if not present:
            continue
        lines = [f"### {title}", "", "| method | " + " | ".join(scenarios) + " |", "|---|" + "---|" * len(scenarios)]
        for m in present:
            lines.append(f"| {m} | " + " | ".join(_cell_text(stats, m, s) for s in scenarios) + " |")
            if m in PAPER_ROWS:
                row = PAPER_ROWS[m]
                lines.append(f"| *paper: {row.label}* | " + " | ".join(f"*{row.text(s)}*" for s in scenarios) + " |")
            placed.add(m)
        blocks.append("\n".join(lines))
    rest = [m for m in methods if m not in placed]
    if rest:
        blocks.append("### Other methods\n\n" + markdown_table(stats, rest, scenarios).rsplit("\n\n", 1)[0])
    blocks.append("Each cell: SR % / CR % / CD m (mean ± std over seeds); *paper* rows are Vu & Liu's "
                  "Tables I and II (20 runs each, on their robot and scenarios).")
    return "\n\n".join(blocks)


def _cell_text(stats: dict[tuple[str, str], CellStats], method: str, scenario: str) -> str:
    cell = stats.get((method, scenario))
    return cell.text() if cell is not None else "-"


#: The table's extra label: a person who joined was never taken into the believed group
#: (``newcomers_excluded`` > 0), the newcomer handled as an obstacle.
NEWCOMER_AS_OBSTACLE = "newcomer_as_obstacle"
_AFTER = FAILURE_LABELS.index("hit_newcomer") + 1
_TABLE_LABELS = (*FAILURE_LABELS[:_AFTER], NEWCOMER_AS_OBSTACLE, *FAILURE_LABELS[_AFTER:])


def label_counts(results: Iterable[dict[str, Any]]) -> dict[tuple[str, str], dict[str, int]]:
    """(method, scenario) -> how many episodes carry each failure label (results.csv's ``a;b`` or a list)."""
    out: dict[tuple[str, str], dict[str, int]] = {}
    for r in results:
        counts = out.setdefault((str(r["method"]), str(r["scenario"])), {})
        raw = r.get("failure_labels") or []
        labels = raw.split(";") if isinstance(raw, str) else list(raw)
        excluded = r.get("newcomers_excluded")
        if excluded not in (None, "") and float(excluded) > 0:
            labels.append(NEWCOMER_AS_OBSTACLE)  # from the metric of that name, not a contract label
        for label in labels:
            if label:
                counts[label] = counts.get(label, 0) + 1
    return out


def labels_table(counts: dict[tuple[str, str], dict[str, int]], stats: dict[tuple[str, str], CellStats],
                 methods: Sequence[str], scenarios: Sequence[str]) -> str:
    """Failure labels per method and scenario: ``label n/N`` for each label some episode carries."""
    lines = ["### Failure labels (episodes with each label / episodes)", "",
             "| method | " + " | ".join(scenarios) + " |", "|---|" + "---|" * len(scenarios)]
    for m in methods:
        cells = []
        for s in scenarios:
            if (m, s) not in stats:
                cells.append("-")
                continue
            n = stats[(m, s)].episodes
            found = counts.get((m, s), {})
            cells.append(", ".join(f"{label} {found[label]}/{n}" for label in _TABLE_LABELS if label in found)
                         or "none")
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    lines += ["", "Labels are computed from the trajectories (`sim/metrics.py`): `followed_leaver` ended nearer a "
                  "person who left than any remaining member; `lost_group` the believed group stopped matching; "
                  "`hit_newcomer` touched a person who joined; `newcomer_as_obstacle` never took a person who "
                  "joined into its believed group (`newcomers_excluded`); `intruded` inside the group's hull or within "
                  "0.45 m of a member; `lagged` the lag rule fired; `collided` any contact."]
    return "\n".join(lines)


def side_by_side(path: Path, plots: Sequence[tuple[str, Path]], columns: int = 2, width_px: int = 900) -> None:
    """The methods' top-down plots of one episode, tiled ``columns`` wide, each captioned with its method."""
    tiles = []
    for method, plot in plots:
        img = cv2.imread(str(plot))
        if img is None:
            raise OSError(f"could not read {plot}")
        scale = width_px / img.shape[1]
        img = cv2.resize(img, (width_px, max(1, round(img.shape[0] * scale))), interpolation=cv2.INTER_AREA)
        caption = np.full((34, width_px, 3), 255, np.uint8)
        cv2.putText(caption, method, (10, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 0), 2, cv2.LINE_AA)
        tiles.append(np.vstack([caption, img]))
    if not tiles:
        return
    height = max(t.shape[0] for t in tiles)
    tiles = [np.vstack([t, np.full((height - t.shape[0], width_px, 3), 255, np.uint8)]) for t in tiles]
    while len(tiles) % columns:
        tiles.append(np.full((height, width_px, 3), 255, np.uint8))
    rows = [np.hstack(tiles[i:i + columns]) for i in range(0, len(tiles), columns)]
    if not cv2.imwrite(str(path), np.vstack(rows)):
        raise OSError(f"could not write {path}")


_COLOURS = [(180, 119, 31), (14, 127, 255), (44, 160, 44), (40, 39, 214), (189, 103, 148), (75, 86, 140)]


def plot_success(path: Path, stats: dict[tuple[str, str], CellStats], methods: Sequence[str],
                 scenarios: Sequence[str]) -> None:
    """Grouped bars of SR % per scenario, one colour a method, drawn with OpenCV."""
    bar_w, left, top, height = 22, 60, 50, 300
    group_w = max(bar_w * len(methods) + 18, 120)  # room for the scenario's label under its bars
    width = left + group_w * len(scenarios) + 20
    img = np.full((top + height + 90 + 18 * len(methods), width, 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(img, "success rate (%) per scenario", (left, 30), font, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    for pct in range(0, 101, 25):
        y = top + height - int(height * pct / 100)
        cv2.line(img, (left - 5, y), (width - 10, y), (220, 220, 220), 1)
        cv2.putText(img, str(pct), (left - 40, y + 5), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    for j, s in enumerate(scenarios):
        x0 = left + j * group_w
        for i, m in enumerate(methods):
            cell = stats.get((m, s))
            if cell is None:
                continue
            h = int(height * cell.success_pct / 100)
            x = x0 + i * bar_w
            cv2.rectangle(img, (x, top + height - h), (x + bar_w - 3, top + height), _COLOURS[i % len(_COLOURS)], -1)
        label = s if len(s) <= 16 else s[:15] + "."
        cv2.putText(img, label, (x0, top + height + 20), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    for i, m in enumerate(methods):
        y = top + height + 45 + 18 * i
        cv2.rectangle(img, (left, y - 10), (left + 12, y), _COLOURS[i % len(_COLOURS)], -1)
        cv2.putText(img, m, (left + 20, y), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"could not write {path}")


# --------------------------------------------------------------------------- sweeps

#: The presets of the simulated VLM (``backend: simulated``): the paper's models and ``paper-group-size``.
SIMULATED_PRESETS = PRESETS
#: The reasoner profile a sweep changes: the one the companion trees ask (``reasoner: vlm``).
SWEPT_PROFILE = "vlm"
#: The format line of a sweep file.
SWEEP_FORMAT = "bt_companion.sweep/1"


@dataclass(frozen=True)
class SweepKey:
    """One sweepable key: how a value is read and how it turns an episode's job into another job.

    ``parse`` takes the value as given (text from ``--sweep``, or a YAML scalar) and returns
    it typed, or raises ValueError with what is wrong; ``apply(job, value)`` returns a new
    job (never changes the one given) or raises ValueError (a name that fits no profile).
    """

    parse: Callable[[Any], Any]
    apply: Callable[[dict[str, Any], Any], dict[str, Any]]
    help: str


def group_sizes() -> list[int]:
    """The sizes N of the installed ``group_size_N`` scenarios."""
    from bt_companion.sim.scenario import scenario_names

    return sorted(int(n[len("group_size_"):]) for n in scenario_names()
                  if n.startswith("group_size_") and n[len("group_size_"):].isdigit())


def _number(value: Any, low: float, high: float, what: str) -> float:
    """A float in low..high from text or a YAML number; ValueError saying the range otherwise."""
    if isinstance(value, bool):
        raise ValueError(f"must be {what} in {low:g}..{high:g}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"must be {what} in {low:g}..{high:g}") from None
    if not math.isfinite(number) or not low <= number <= high:
        raise ValueError(f"must be {what} in {low:g}..{high:g}")
    return number


def _parse_group_size(value: Any) -> int:
    sizes = group_sizes()
    text = str(value).strip()
    if isinstance(value, bool) or not text.isdigit() or int(text) not in sizes:
        raise ValueError(f"no scenario group_size_{text}; sizes: {', '.join(map(str, sizes))}")
    return int(text)


def _parse_reasoner(value: Any) -> str:
    text = str(value).strip() if isinstance(value, (str, int, float)) and not isinstance(value, bool) else ""
    if not text or len(text) > 100 or any(c.isspace() or c == "," for c in text):
        raise ValueError("must be a reasoner profile name, 'offline' or a simulated VLM preset")
    return text


def _parse_accuracy(value: Any) -> float:
    return _number(value, 0.0, 1.0, "an accuracy")


def _parse_latency(value: Any) -> float:
    from bt_companion.reasoning.profiles import MAX_SECONDS

    return _number(value, 0.0, MAX_SECONDS, "seconds")


def _vlm_profile(job: dict[str, Any]) -> dict[str, Any] | None:
    """A copy of the job's ``vlm`` profile as the run config defines it (None: none defined)."""
    import copy

    profile = ((job.get("config") or {}).get("reasoners") or {}).get(SWEPT_PROFILE)
    return copy.deepcopy(dict(profile)) if isinstance(profile, dict) else None


def _with_vlm(job: dict[str, Any], profile: dict[str, Any]) -> dict[str, Any]:
    """The job with its run config's ``vlm`` profile replaced (the config copied, never changed)."""
    import copy

    config = copy.deepcopy(job.get("config") or {})
    config["reasoners"] = {**(config.get("reasoners") or {}), SWEPT_PROFILE: profile}
    return {**job, "config": config}


def _apply_group_size(job: dict[str, Any], size: int) -> dict[str, Any]:
    return {**job, "scenario": f"group_size_{size}"}


def _apply_reasoner(job: dict[str, Any], name: str) -> dict[str, Any]:
    import copy

    defined = (job.get("config") or {}).get("reasoners") or {}
    if name in defined and isinstance(defined[name], dict):
        return _with_vlm(job, copy.deepcopy(dict(defined[name])))
    if name == "offline":
        return _with_vlm(job, {"backend": "geometric"})
    if name in SIMULATED_PRESETS:
        return _with_vlm(job, {"backend": "simulated", "preset": name})
    shown = f"--config's profiles {', '.join(sorted(defined))}, " if defined else ""
    raise ValueError(f"not a reasoner: {shown}offline, or a simulated VLM preset ({', '.join(SIMULATED_PRESETS)})")


def _apply_accuracy(job: dict[str, Any], accuracy: float) -> dict[str, Any]:
    from bt_companion.reasoning.backends import WORKER_KEYS

    profile = _vlm_profile(job) or {}
    if profile.get("backend") != "simulated":
        # another backend's options mean nothing to the simulated VLM; how the worker treats the
        # profile (its latency, deadline, period) is kept, so only the answers' accuracy changes
        profile = {**{k: v for k, v in profile.items() if k in WORKER_KEYS}, "backend": "simulated"}
    return _with_vlm(job, {**profile, "accuracy": accuracy})


def _apply_latency(job: dict[str, Any], seconds: float) -> dict[str, Any]:
    profile = _vlm_profile(job) or {"backend": "geometric"}  # what ``vlm`` is without a reasoners section
    return _with_vlm(job, {**profile, "latency": seconds})


#: The sweepable keys, in the order they are applied (a reasoner first, then its accuracy and
#: latency): a new key is one entry here.
SWEEP_KEYS: dict[str, SweepKey] = {
    "group_size": SweepKey(_parse_group_size, _apply_group_size,
                           "the scenario group_size_N (installed: 3, 5, 7, 9, 12), not with --scenarios"),
    "reasoner": SweepKey(_parse_reasoner, _apply_reasoner,
                         "reasoner profile vlm becomes --config's profile NAME, offline (geometric), or the "
                         "simulated VLM preset NAME"),
    "accuracy": SweepKey(_parse_accuracy, _apply_accuracy,
                         "0..1: the simulated VLM's accuracy (reasoners.vlm.accuracy; backend simulated)"),
    "latency": SweepKey(_parse_latency, _apply_latency, "seconds: reasoners.vlm.latency (fixed)"),
}


@dataclass(frozen=True)
class Sweep:
    """Keys and their values, as given; the bench runs the cartesian product of them.

    ``origins`` says where each key was given (``--sweep`` or ``FILE:LINE``), for errors found
    when the values are applied.
    """

    values: dict[str, tuple[Any, ...]]
    origins: dict[str, str]

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(self.values)

    def combinations(self) -> list[dict[str, Any]]:
        """Every combination of one value a key, the first key's values outermost; ``[{}]`` with no keys."""
        return [dict(zip(self.keys, combo, strict=True)) for combo in itertools.product(*self.values.values())]

    def apply(self, job: dict[str, Any], combination: dict[str, Any]) -> dict[str, Any]:
        """The job with a combination's values applied in SWEEP_KEYS' order; UserError naming the value."""
        from bt_companion.errors import UserError

        for key, entry in SWEEP_KEYS.items():
            if key in combination:
                try:
                    job = entry.apply(job, combination[key])
                except ValueError as exc:
                    raise UserError(f"{self.origins.get(key, '--sweep')}: {key}={combination[key]}: {exc}") from None
        return job


def sweep_label(combination: dict[str, Any]) -> str:
    """``group_size=5, reasoner=gpt-4.1``: a combination in headings and progress lines."""
    return ", ".join(f"{k}={v}" for k, v in combination.items())


def sweep_columns(combination: dict[str, Any]) -> dict[str, Any]:
    """A combination as results.csv's ``sweep_<key>`` columns."""
    return {f"{SWEEP_PREFIX}{k}": v for k, v in combination.items()}


def _add_key(values: dict[str, tuple[Any, ...]], origins: dict[str, str], key: str, raw: Sequence[Any],
             where: str, value_where: Sequence[str]) -> None:
    """Check and add one key's values; UserError (one line) naming where the key (and each value) was given."""
    from bt_companion.errors import UserError, did_you_mean

    if key not in SWEEP_KEYS:
        raise UserError(f"{where}: unknown sweep key '{key}'{did_you_mean(key, SWEEP_KEYS)}; "
                        f"keys: {', '.join(SWEEP_KEYS)}")
    if key in values:
        raise UserError(f"{where}: sweep key '{key}' given twice (first at {origins[key]})")
    if not raw:
        raise UserError(f"{where}: {key}: no values")
    parsed: list[Any] = []
    for i, value in enumerate(raw):
        try:
            typed = SWEEP_KEYS[key].parse(value)
        except ValueError as exc:
            raise UserError(f"{value_where[i]}: {key}={value}: {exc}") from None
        if typed in parsed:
            raise UserError(f"{value_where[i]}: {key}={value}: given twice")
        parsed.append(typed)
    values[key] = tuple(parsed)
    origins[key] = where


def parse_sweeps(specs: Sequence[str]) -> Sweep:
    """``--sweep`` arguments (``KEY=V1,V2,...`` or a sweep file each) as one Sweep; UserError on bad input."""
    from bt_companion.errors import UserError

    values: dict[str, tuple[Any, ...]] = {}
    origins: dict[str, str] = {}
    for spec in specs:
        if Path(spec).is_file() or spec.endswith((".yaml", ".yml")):
            _load_sweep_file(Path(spec), values, origins)
            continue
        key, sep, rest = spec.partition("=")
        if not sep or not key.strip():
            raise UserError(f"--sweep {spec}: give KEY=V1,V2,... (keys: {', '.join(SWEEP_KEYS)}) or a sweep file")
        raw = [v.strip() for v in rest.split(",")]
        if any(v == "" for v in raw):
            raise UserError(f"--sweep {spec}: an empty value")
        _add_key(values, origins, key.strip(), raw, "--sweep", [f"--sweep {spec}"] * len(raw))
    return Sweep(values, origins)


def _load_sweep_file(path: Path, values: dict[str, tuple[Any, ...]], origins: dict[str, str]) -> None:
    """A ``bt_companion.sweep/1`` file: ``format:`` and ``sweep: {KEY: [V1, V2, ...]}``."""
    from bt_companion.errors import UserError
    from bt_companion.yamlsrc import line_of, load_yaml

    if not path.is_file():
        raise UserError(f"--sweep {path}: no such file")
    data = load_yaml(path)  # a syntax error is a UserError naming the file and line
    if not isinstance(data, dict):
        raise UserError(f"{path}: a sweep file must be a mapping with 'format: {SWEEP_FORMAT}' and 'sweep:'")
    for field in data:
        if field not in ("format", "sweep"):
            raise UserError(f"{path}:{line_of(data, field)}: {field}: unknown field; fields: format, sweep")
    if data.get("format") != SWEEP_FORMAT:
        shown = data.get("format") if isinstance(data.get("format"), (str, int, float)) else "missing"
        raise UserError(f"{path}:{line_of(data, 'format', 1)}: format: {shown}: must be {SWEEP_FORMAT}")
    sweep = data.get("sweep")
    if not isinstance(sweep, dict) or not sweep:
        raise UserError(f"{path}:{line_of(data, 'sweep', 1)}: sweep: must be a mapping of keys to lists of values")
    for key, raw in sweep.items():
        where = f"{path}:{line_of(sweep, key)}"
        items = raw if isinstance(raw, list) else [raw]
        if any(isinstance(v, (dict, list)) or v is None for v in items):
            raise UserError(f"{where}: sweep: {key}: values must be a list of numbers or names")
        _add_key(values, origins, str(key), items, where,
                 [f"{path}:{line_of(raw, i, line_of(sweep, key))}" for i in range(len(items))])


# --------------------------------------------------------------------------- sweep tables and figure


def sweep_table(results: Iterable[dict[str, Any]], methods: Sequence[str], key: str,
                values: Sequence[Any]) -> str:
    """Method x value of one swept key: ``SR % / CR %`` over all the value's scenarios and seeds."""
    column = f"{SWEEP_PREFIX}{key}"
    cells: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in results:
        cells.setdefault((str(r["method"]), str(r.get(column, ""))), []).append(r)
    lines = [f"### SR % / CR % against {key}", "", "| method | " + " | ".join(f"{key}={v}" for v in values) + " |",
             "|---|" + "---|" * len(values)]
    for m in methods:
        row = []
        for v in values:
            rows = cells.get((m, str(v)))
            if not rows:
                row.append("-")
                continue
            sr = 100.0 * sum(_truthy(r["success"]) for r in rows) / len(rows)
            cr = 100.0 * sum(_truthy(r["collision"]) for r in rows) / len(rows)
            row.append(f"{sr:.0f} / {cr:.0f}")
        lines.append(f"| {m} | " + " | ".join(row) + " |")
    lines += ["", f"Each cell: SR % / CR % over every scenario and seed run with that {key}."]
    return "\n".join(lines)


def sweep_lines(results: Iterable[dict[str, Any]], methods: Sequence[str],
                sweep: Sweep) -> list[tuple[str, list[float | None]]]:
    """SR % against the first key's values: one (label, SR % per value, None where not run) a line.

    A line is a method with one value of each other key (``companion, reasoner=gpt-4.1``).
    """
    first, others = sweep.keys[0], sweep.keys[1:]
    groups: dict[tuple[str, tuple[str, ...], str], list[bool]] = {}
    for r in results:
        rest = tuple(str(r.get(f"{SWEEP_PREFIX}{k}", "")) for k in others)
        groups.setdefault((str(r["method"]), rest, str(r.get(f"{SWEEP_PREFIX}{first}", ""))), []).append(
            _truthy(r["success"]))
    lines = []
    for m in methods:
        for rest_combo in itertools.product(*(sweep.values[k] for k in others)):
            rest = tuple(map(str, rest_combo))
            ys = [groups.get((m, rest, str(v))) for v in sweep.values[first]]
            if not any(ys):
                continue
            label = ", ".join([m, *(f"{k}={v}" for k, v in zip(others, rest, strict=True))])
            lines.append((label, [100.0 * sum(y) / len(y) if y else None for y in ys]))
    return lines


def plot_sweep(path: Path, results: Iterable[dict[str, Any]], methods: Sequence[str], sweep: Sweep) -> None:
    """sweep.png: SR % against the first swept key, one line a (method, other keys' values).

    With matplotlib (installed with the ``bench`` extra) when it imports, else drawn with
    OpenCV as the other figures are, so the bench never needs it. Numeric values (group
    sizes, accuracies, latencies) are placed by value; names (reasoners) evenly.
    """
    key = sweep.keys[0]
    xs_given = list(sweep.values[key])
    numeric = all(isinstance(v, (int, float)) for v in xs_given)
    xs = [float(v) for v in xs_given] if numeric else [float(i) for i in range(len(xs_given))]
    lines = sweep_lines(results, methods, sweep)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        _plot_sweep_cv(path, key, xs, [str(v) for v in xs_given], lines)
        return
    fig, ax = plt.subplots(figsize=(7.5, 4.5), dpi=120)
    for i, (label, ys) in enumerate(lines):
        points = [(x, y) for x, y in zip(xs, ys, strict=True) if y is not None]
        ax.plot([p[0] for p in points], [p[1] for p in points], marker="os^Dv<>"[i % 7], label=label,
                linestyle="-" if i < 10 else "--", alpha=0.85, markersize=7 - (i % 3))  # equal lines stay visible
    ax.set_xticks(xs, [str(v) for v in xs_given])
    ax.set_xlabel(key)
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-5, 105)
    ax.grid(True, alpha=0.3)
    ax.set_title(f"success rate against {key}")
    if lines:
        ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    try:
        fig.savefig(path)
    finally:
        plt.close(fig)


def _plot_sweep_cv(path: Path, key: str, xs: Sequence[float], ticks: Sequence[str],
                   lines: Sequence[tuple[str, Sequence[float | None]]]) -> None:
    """sweep.png drawn with OpenCV: the same axes and lines as the matplotlib figure."""
    left, top, width, height = 60, 50, 560, 300
    img = np.full((top + height + 70 + 18 * len(lines), left + width + 40, 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(img, f"success rate (%) against {key}", (left, 30), font, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    lo, hi = min(xs), max(xs)
    span = hi - lo or 1.0

    def px(x: float, y: float) -> tuple[int, int]:
        return left + int(width * (x - lo) / span), top + height - int(height * y / 100)

    for pct in range(0, 101, 25):
        y = px(lo, pct)[1]
        cv2.line(img, (left, y), (left + width, y), (220, 220, 220), 1)
        cv2.putText(img, str(pct), (left - 40, y + 5), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    for x, tick in zip(xs, ticks, strict=True):
        cv2.putText(img, tick[:14], (px(x, 0)[0] - 10, top + height + 20), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    for i, (label, ys) in enumerate(lines):
        colour = _COLOURS[i % len(_COLOURS)]
        points = [px(x, y) for x, y in zip(xs, ys, strict=True) if y is not None]
        for a, b in itertools.pairwise(points):
            cv2.line(img, a, b, colour, 2, cv2.LINE_AA)
        for p in points:
            cv2.circle(img, p, 4, colour, -1, cv2.LINE_AA)
        y = top + height + 45 + 18 * i
        cv2.rectangle(img, (left, y - 10), (left + 12, y), colour, -1)
        cv2.putText(img, label, (left + 20, y), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"could not write {path}")
