"""Methods x scenarios x seeds: the paper's results table, from episode results.

Aggregation is kept apart from running so that it can be tested on hand-made results and
re-run on a saved ``results.csv``. The table is the paper's layout (Table I): one row a
method (tree), one column a scenario, each cell ``SR / CR / CD mean ± std`` where SR and CR
are percentages of episodes and CD is the comfortable distance in metres.
"""

from __future__ import annotations

import csv
import math
import multiprocessing
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bt_companion.sim.metrics import FAILURE_LABELS

#: Columns of results.csv: the episode's identity, then the contract's metrics.
CSV_FIELDS = ("method", "scenario", "seed", "perception", "success", "collision", "comfortable_distance_m",
              "min_member_distance_m", "intimate_intrusion_s", "lag_max_s", "group_id_accuracy",
              "membership_change_delay_s", "reasoner_calls", "reasoner_latency_s", "fallback_s",
              "tick_ms_p50", "tick_ms_p95", "real_time_factor", "min_person_distance_m", "stranger_intrusion_s",
              "collisions_moving", "collisions_at_rest", "gate_interventions", "failure_labels", "stale_stop_s",
              "command_limit_violations", "faults_file", "newcomers_excluded", "gate")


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


def write_csv(path: Path, results: Iterable[dict[str, Any]]) -> None:
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_FIELDS, extrasaction="ignore")
        writer.writeheader()
        for r in results:
            writer.writerow({k: _cell(r.get(k)) for k in CSV_FIELDS})


#: What makes two episodes the same episode, for resuming a bench: a results.csv row with this key is not re-run.
RESUME_KEY = ("method", "scenario", "seed", "perception", "faults_file", "gate")
#: Key columns an older results.csv may lack, and the value they stood for then.
_KEY_DEFAULTS = {"gate": "True"}


def episode_key(row: dict[str, Any]) -> tuple[str, ...]:
    """An episode's identity as text, equal for a fresh result and its row read back from results.csv."""
    return tuple(_KEY_DEFAULTS.get(k, "") if row.get(k) in (None, "") else str(row.get(k)) for k in RESUME_KEY)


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
    """results.csv written a row at a time as episodes finish, so a bench that stops can be resumed."""

    def __init__(self, path: Path) -> None:
        new = not path.exists() or path.stat().st_size == 0
        self._file = path.open("a", newline="", encoding="utf-8")
        self._writer = csv.DictWriter(self._file, fieldnames=CSV_FIELDS, extrasaction="ignore")
        if new:
            self._writer.writeheader()
            self._file.flush()

    def add(self, result: dict[str, Any]) -> None:
        self._writer.writerow({k: _cell(result.get(k)) for k in CSV_FIELDS})
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def _cell(value: Any) -> Any:
    """A CSV cell: a list (``failure_labels``) as ``a;b``."""
    return ";".join(map(str, value)) if isinstance(value, (list, tuple)) else value


def _run_job(job: tuple[int, dict[str, Any], bool]) -> tuple[int, dict[str, Any]]:
    from bt_companion.errors import UserError
    from bt_companion.sim.runner import run_episode

    index, kwargs, catch = job
    if not catch:
        return index, run_episode(**kwargs)
    try:
        return index, run_episode(**kwargs)
    except UserError:
        raise
    except Exception as exc:  # an episode that crashed is a result (a failure), not the end of the sweep
        scenario = kwargs.get("scenario")
        return index, {"success": False, "collision": False, "seed": kwargs.get("seed"),
                       "scenario": getattr(scenario, "name", scenario), "error": f"{type(exc).__name__}: {exc}"}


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
    ``error`` (the exception in one line).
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
