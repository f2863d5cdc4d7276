"""``bt-companion eval-groups``: score the geometric reasoner's scene partition on ETH/UCY data.

    bt-companion eval-groups --obsmat PATH --groups PATH [--window-s 3.2] [--stride-s 1.6]
                             [--method partition|threshold|singletons]
                             [--predictions-out FILE.csv] [--json]

(docs/ARCHITECTURE.md, "Group identification on real data", contract.) Each window's people are
partitioned by ``GeometricReasoner.partition`` with its built-in parameter set (the same for
every sequence), and scored with G-MITRE precision/recall/F1 (Solera et al., TPAMI 2016)
and exact-group F1, beside the all-singletons floor. The reasoner looks at each person's
trajectory up to the window's end over its own lookback (``window_s`` of its partition
parameters, 20 s), never past the window's end, and one reasoner answers the windows in time
order, so it carries its previous answer (pair hysteresis) as it would online. ``--predictions-out`` writes
``window_start_frame,window_end_frame,ped_id,group``: one row per person per window; every
group, singletons included, gets a label of its own (``w<start>_g<k>``).

``--method`` picks what is scored as ``gmitre`` (and written by ``--predictions-out``):
``partition``, the shipped method (default); ``threshold``, the plain detector with no fitted
parameter (mean distance <= 2 m and mean velocity difference <= 0.5 m/s over the window,
connected components); ``singletons``, everyone alone. The threshold detector and the floor are
always reported beside it, so no change can silently fall below them.

JSON keys: ``obsmat``, ``groups``, ``window_s``, ``stride_s``, ``windows``, ``people``,
``method``, ``gmitre`` {precision, recall, f1}, ``exact`` {precision, recall, f1}, ``singletons``
{precision, recall, f1, exact_f1}, ``threshold`` {precision, recall, f1, exact_f1}, ``params``
(the partition parameters; null for the other methods).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
from pathlib import Path

from bt_companion.errors import UserError
from bt_companion.reasoning.ethucy import Obsmat, read_groups, read_obsmat
from bt_companion.reasoning.geometric import GeometricReasoner
from bt_companion.reasoning.grouping import singletons_partition, threshold_partition
from bt_companion.reasoning.groups_eval import GroupEval, evaluate

METHODS = ("partition", "threshold", "singletons")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "eval-groups", help="G-MITRE of the geometric group partition on ETH/UCY annotations"
    )
    parser.add_argument("--obsmat", required=True, help="obsmat.txt (frame id x z y vx vz vy)")
    parser.add_argument("--groups", required=True, help="groups.txt (one group of IDs per line)")
    parser.add_argument("--window-s", type=float, default=3.2, help="window length in seconds (3.2)")
    parser.add_argument("--stride-s", type=float, default=1.6, help="step between windows in seconds (1.6)")
    parser.add_argument("--method", choices=METHODS, default="partition",
                        help="what is scored: the shipped partition (default), the plain threshold "
                             "detector, or everyone alone; the last two are always reported beside it")
    parser.add_argument("--predictions-out", default=None, metavar="FILE.csv",
                        help="write window_start_frame,window_end_frame,ped_id,group")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def _positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and 0 < value <= 3600.0):
        raise UserError(f"{name} must be a number of seconds in (0, 3600], got {value}")
    return value


def run(args: argparse.Namespace) -> int:
    window_s = _positive("--window-s", args.window_s)
    stride_s = _positive("--stride-s", args.stride_s)
    obs = read_obsmat(args.obsmat)
    groups = read_groups(args.groups, known_ids=set(obs.person_ids()))
    reasoner = GeometricReasoner()
    result = score_method(args.method, obs, groups, window_s, stride_s, reasoner)
    threshold = result if args.method == "threshold" else score_method("threshold", obs, groups, window_s, stride_s)
    if args.predictions_out:
        write_predictions(Path(args.predictions_out), result)
    report = as_json(args, result, threshold, window_s, stride_s, reasoner)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(format_table(report))
    return 0


def score_method(method: str, obs: Obsmat, groups: list[frozenset[int]], window_s: float, stride_s: float,
                 reasoner: GeometricReasoner | None = None) -> GroupEval:
    """One method of ``METHODS`` over a sequence's windows (a fresh reasoner unless one is given)."""
    if method == "partition":
        r = reasoner or GeometricReasoner()
        return evaluate(obs, groups, r.partition, window_s, stride_s, history_s=r.partition_params.window_s)
    if method == "threshold":
        return evaluate(obs, groups, lambda scene: threshold_partition(scene, window_s), window_s, stride_s)
    if method == "singletons":
        return evaluate(obs, groups, singletons_partition, window_s, stride_s)
    raise UserError(f"--method must be one of {', '.join(METHODS)}, got '{method}'")


def write_predictions(path: Path, result: GroupEval) -> None:
    """One row per person per window; a group label unique to its window."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["window_start_frame", "window_end_frame", "ped_id", "group"])
            for win in result.windows:
                groups = sorted(win.predicted, key=min)
                for k, g in enumerate(groups):
                    for pid in sorted(g):
                        w.writerow([win.start_frame, win.end_frame, pid, f"w{win.start_frame}_g{k}"])
    except OSError as exc:
        raise UserError(f"{path}: cannot write predictions ({exc.strerror or exc})") from exc


def as_json(
    args: argparse.Namespace, result: GroupEval, threshold: GroupEval, window_s: float, stride_s: float,
    reasoner: GeometricReasoner,
) -> dict:
    s, f, th = result.score, result.floor, threshold.score
    return {
        "obsmat": str(args.obsmat),
        "groups": str(args.groups),
        "window_s": window_s,
        "stride_s": stride_s,
        "windows": s.windows,
        "people": result.people,
        "method": args.method,
        "gmitre": {"precision": s.precision, "recall": s.recall, "f1": s.f1},
        "exact": {"precision": s.exact_precision, "recall": s.exact_recall, "f1": s.exact_f1},
        "singletons": {"precision": f.precision, "recall": f.recall, "f1": f.f1, "exact_f1": f.exact_f1},
        "threshold": {"precision": th.precision, "recall": th.recall, "f1": th.f1, "exact_f1": th.exact_f1},
        "params": dataclasses.asdict(reasoner.partition_params) if args.method == "partition" else None,
    }


def format_table(r: dict) -> str:
    g, e, f, th, m = r["gmitre"], r["exact"], r["singletons"], r["threshold"], r["method"]
    lines = [
        f"{r['obsmat']}: {r['people']} people, {r['windows']} windows of {r['window_s']:g} s "
        f"every {r['stride_s']:g} s",
        f"{'':24}{'precision':>10}{'recall':>10}{'F1':>10}",
        f"{'G-MITRE ' + m:24}{g['precision']:10.3f}{g['recall']:10.3f}{g['f1']:10.3f}",
    ]
    if m != "threshold":
        lines.append(f"{'G-MITRE threshold':24}{th['precision']:10.3f}{th['recall']:10.3f}{th['f1']:10.3f}")
    if m != "singletons":
        lines.append(f"{'G-MITRE singletons':24}{f['precision']:10.3f}{f['recall']:10.3f}{f['f1']:10.3f}")
    lines += [f"{'exact-group ' + m:24}{e['precision']:10.3f}{e['recall']:10.3f}{e['f1']:10.3f}"]
    if m != "threshold":
        lines.append(f"{'exact-group threshold':24}{'':10}{'':10}{th['exact_f1']:10.3f}")
    return "\n".join(lines)
