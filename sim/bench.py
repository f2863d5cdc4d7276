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

#: Columns of results.csv: the episode's identity, then the contract's metrics.
CSV_FIELDS = ("method", "scenario", "seed", "perception", "success", "collision", "comfortable_distance_m",
              "min_member_distance_m", "intimate_intrusion_s", "lag_max_s", "group_id_accuracy",
              "membership_change_delay_s", "reasoner_calls", "reasoner_latency_s", "fallback_s",
              "tick_ms_p50", "tick_ms_p95", "real_time_factor", "min_person_distance_m", "stranger_intrusion_s",
              "collisions_moving", "collisions_at_rest", "gate_interventions", "failure_labels", "stale_stop_s",
              "command_limit_violations", "faults_file")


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
