"""``bt-companion eval-cells``: score a reasoner's cell choices on generated scenes.

    bt-companion eval-cells [--reasoner PROFILE] [--config FILE] [--scenes 30] [--seed 0]
                            [--every-s 0.5] [--csv FILE] [--json] [--failures N]

Runs ``--scenes`` generated scenes (5-12 people; members leaving, newcomers joining,
passers-by, obstacles; see :mod:`bt_companion.reasoning.cells_eval`), asks the reasoner
for a cell every 0.5 s (``--every-s``) of each scene, and judges every answer with the
paper's three criteria (valid region, no interference, smooth and socially appropriate). Prints success % (per
answer and per scene), each criterion's pass rate and the latency per answer (wall
time; median, p95 and the median for 12-person scenes). The reasoner is any profile of the
run config (``--config``'s ``reasoners:``), or ``offline`` (the geometric reasoner) by default.
The group handed to the reasoner is the true one, so this scores cell selection alone.

JSON keys: ``backend``, ``profile``, ``scenes``, ``answers``, ``success_pct``,
``criteria_pct`` {valid_region, no_interference, smooth_social}, ``scene_success_pct``,
``latency_ms`` {median, p95, median_12_people}, ``success_pct_by_kind``, ``failures``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path
from typing import Any

from bt_companion.config import load_run_config
from bt_companion.errors import UserError
from bt_companion.reasoning.cells_eval import AnswerRecord, generate_scene, run_scene, summarise

MIN_SCENES = 30


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "eval-cells", help="score a reasoner's cell selection on generated scenes (paper's 3 criteria)"
    )
    parser.add_argument("--reasoner", default="offline", metavar="PROFILE",
                        help="reasoner profile from --config (default: offline = geometric)")
    parser.add_argument("--config", metavar="FILE", help="run configuration YAML with 'reasoners:'")
    parser.add_argument("--scenes", type=int, default=MIN_SCENES, help=f"number of scenes (>= {MIN_SCENES})")
    parser.add_argument("--seed", type=int, default=0, help="scene generator seed (default 0)")
    parser.add_argument("--every-s", type=float, default=0.5, metavar="S",
                        help="ask every S seconds of each scene (default 0.5; e.g. 2 for a network VLM)")
    parser.add_argument("--csv", metavar="FILE", help="write one row per answer")
    parser.add_argument("--failures", type=int, default=10, metavar="N", help="list up to N failed answers")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)



def _reasoner(profile_name: str, config: dict[str, Any]) -> tuple[Any, str]:
    from bt_companion.reasoning.profiles import build_reasoner, resolve_profile

    profile = resolve_profile(config, profile_name)
    return build_reasoner(profile), profile.backend


def run(args: argparse.Namespace) -> int:
    if args.scenes < MIN_SCENES:
        raise UserError(f"--scenes must be at least {MIN_SCENES} (the paper's benchmark size), got {args.scenes}")
    if not (math.isfinite(args.every_s) and 0.1 <= args.every_s <= 9.0):
        raise UserError(f"--every-s must be between 0.1 and 9 seconds, got {args.every_s}")
    if args.failures < 0:
        raise UserError(f"--failures must not be negative, got {args.failures}")
    reasoner, backend = _reasoner(args.reasoner, load_run_config(args.config))
    records: list[AnswerRecord] = []
    for k in range(args.scenes):
        records.extend(run_scene(generate_scene(k, seed=args.seed), reasoner.select_cell, seed=args.seed,
                                 query_period_s=args.every_s))
    report = summarise(getattr(reasoner, "name", backend), records, max_failures=args.failures)
    if args.csv:
        _write_csv(Path(args.csv), records)
    out = report.as_dict()
    out["profile"] = args.reasoner
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(_table(out))
    return 0


def _write_csv(path: Path, records: list[AnswerRecord]) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["scene", "kind", "people", "t", "row", "col", "latency_ms", "valid_region",
                        "no_interference", "smooth_social", "success", "reasons"])
            for r in records:
                v = r.verdict
                w.writerow([r.scene, r.kind, r.people, f"{r.t:.1f}", r.row, r.col, f"{r.latency_s * 1e3:.3f}",
                            int(v.valid), int(v.no_interference), int(v.smooth_social), int(v.success),
                            "; ".join(v.reasons)])
    except OSError as exc:
        raise UserError(f"{path}: cannot write CSV ({exc.strerror or exc})") from exc


def _table(r: dict) -> str:
    c, lat = r["criteria_pct"], r["latency_ms"]
    m12 = "n/a" if lat["median_12_people"] is None else f"{lat['median_12_people']:.2f} ms"
    lines = [
        f"eval-cells: reasoner {r['profile']} ({r['backend']}), {r['scenes']} scenes, {r['answers']} answers",
        f"  success            {r['success_pct']:6.1f} % of answers, {r['scene_success_pct']:.1f} % of scenes",
        f"  valid region       {c['valid_region']:6.1f} %",
        f"  no interference    {c['no_interference']:6.1f} %",
        f"  smooth and social  {c['smooth_social']:6.1f} %",
        "  by kind            " + ", ".join(f"{k} {v:.1f} %" for k, v in r["success_pct_by_kind"].items()),
        f"  latency            median {lat['median']:.2f} ms, p95 {lat['p95']:.2f} ms, median with 12 people {m12}",
    ]
    if r["failures"]:
        lines.append("  failures:")
        lines.extend(f"    {f}" for f in r["failures"])
    return "\n".join(lines)
