"""The honest fitting protocol of the scene partition (issue 11): fit on one ETH sequence, score the other.

    .venv/bin/python benchmarks/fit_grouping.py                    # the grid below, both directions
    .venv/bin/python benchmarks/fit_grouping.py --json fit.json    # also the numbers as JSON
    .venv/bin/python benchmarks/fit_grouping.py --data DIR         # DIR/seq_eth, DIR/seq_hotel

Why: the shipped defaults of ``PartitionParams`` were searched on the very sequences
``eval-groups`` scores, so their scores are in-sample. Here every parameter set of a declared
grid (``GRID``: the partition's fitted parameters, each over a range its docstring argues for)
is scored on seq_eth and on seq_hotel; the set that scores best on one sequence is then scored
on the other. That cross-sequence score is the figure to report; the in-sample score stands
beside it, with the plain threshold detector and the all-singletons floor (``eval-groups
--method``), which have no fitted parameter. The shipped defaults are scored the same way, and
the script says how far they score above the cross-sequence figure on each sequence (more
than ``TOLERANCE`` is what choosing them on that sequence bought).

Windows are those of ``eval-groups`` (3.2 s, stepped 1.6 s, the 20 s lookback), scored with the
same G-MITRE; pair statistics are computed once per window and reused by every parameter set,
and each set answers the windows in time order with its own memory (``OnlinePartition``), as
the reasoner does online. Ties go to the earlier set in grid order.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from bt_companion.errors import UserError
from bt_companion.model import Scene
from bt_companion.reasoning.ethucy import read_groups, read_obsmat
from bt_companion.reasoning.gmitre import GroupScore, score_window
from bt_companion.reasoning.grouping import (
    OnlinePartition,
    PairStats,
    PartitionParams,
    pair_stats,
    singletons_partition,
    threshold_partition,
)
from bt_companion.reasoning.groups_eval import iter_windows, truth_partition

SEQUENCES = ("seq_eth", "seq_hotel")
WINDOW_S, STRIDE_S = 3.2, 1.6  # eval-groups' defaults
TOLERANCE = 0.02  # how far the shipped defaults' cross-sequence scores may trail the single-sequence fits

#: The fitted parameters and the values tried. Distance scales: Hall's personal zone ends at
#: 1.2 m and the near social zone at 2.1 m, so companions' mean offsets stay within about 2 m;
#: velocity scale: companions differ by about 0.2 m/s, strangers in one stream by 0.3-0.6 m/s;
#: the spacing term on or off; the merge guard strict or lax; growing of larger groups (Moussaid
#: et al. 2010: looser formations the bigger the group) on or off.
GRID: dict[str, list[Any]] = {
    "longitudinal_scale_m": [1.5, 1.85, 2.2, 2.6],
    "lateral_scale_m": [1.5, 1.85, 2.2, 2.6],
    "velocity_scale_mps": [0.8, 1.1, 1.4],
    "distance_std_scale_m": [0.0, 1.8],
    "merge_mean_cost": [1.2, 1.7],
    "grow": ["off", "from 3", "from 2"],
}
#: What each ``grow`` value sets: off (a threshold <= 1 never grows), from three people on (the
#: default), from pairs on (the defaults before issue 11).
GROW = {"off": {"grow_cost": 1.0, "grow_cost_per_member": 0.0},
        "from 3": {"grow_cost": 1.0, "grow_cost_per_member": 0.2},
        "from 2": {"grow_cost": 1.2, "grow_cost_per_member": 0.1}}


def default_data_dir() -> Path:
    here = Path(__file__).resolve().parents[1]
    for candidate in (os.environ.get("BT_COMPANION_ETH_DIR"), here.parent / "shared" / "datasets" / "eth_ewap",
                      "/work/shared/datasets/eth_ewap"):
        if candidate and (Path(candidate) / "seq_eth" / "obsmat.txt").exists():
            return Path(candidate)
    return here.parent / "shared" / "datasets" / "eth_ewap"


@dataclasses.dataclass(frozen=True)
class CachedWindow:
    """One window: its time, people, truth, the window alone (for the baselines) and its pair statistics."""

    t: float
    ids: list[int]
    truth: list[frozenset[int]]
    scene: Scene
    stats: PairStats | None


def load_windows(data: Path, seq: str, lookback_s: float) -> list[CachedWindow]:
    """The sequence's eval-groups windows, with the 20 s pair statistics computed once."""
    obs = read_obsmat(data / seq / "obsmat.txt")
    groups = read_groups(data / seq / "groups.txt", known_ids=set(obs.person_ids()))
    params = PartitionParams(window_s=lookback_s)
    out = []
    # the baselines see each window alone, as eval-groups gives it to them; the partition its lookback
    alone = list(iter_windows(obs, WINDOW_S, STRIDE_S))
    for w, a in zip(iter_windows(obs, WINDOW_S, STRIDE_S, history_s=lookback_s), alone, strict=True):
        ids = [tr.id for tr in w.scene.tracks]
        out.append(CachedWindow(w.scene.t, ids, truth_partition(sorted(ids), groups), a.scene,
                                pair_stats(w.scene, params) if ids else None))
    return out


def params_of(point: dict[str, Any]) -> PartitionParams:
    """A grid point as PartitionParams (the defaults for everything the grid does not set)."""
    values = {k: v for k, v in point.items() if k != "grow"}
    values.update(GROW[point.get("grow", "from 3")])
    return dataclasses.replace(PartitionParams(), **values)


def f1_of(windows: list[CachedWindow], params: PartitionParams) -> float:
    """G-MITRE F1 of one parameter set over a sequence, answered online in time order."""
    online = OnlinePartition(params)
    total = GroupScore()
    for w in windows:
        total = total + score_window(w.truth, online(w.t, w.ids, w.stats))
    return total.f1


def baseline_f1(windows: list[CachedWindow], partition: Callable[[Scene], list[frozenset[int]]]) -> float:
    total = GroupScore()
    for w in windows:
        total = total + score_window(w.truth, partition(w.scene))
    return total.f1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=None, help="folder with seq_eth/ and seq_hotel/")
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = parser.parse_args(argv)
    data = args.data or default_data_dir()
    lookback = PartitionParams().window_s
    try:
        windows = {seq: load_windows(data, seq, lookback) for seq in SEQUENCES}
    except (UserError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    keys = list(GRID)
    points = [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*GRID.values())]
    t0 = time.perf_counter()
    scores: list[dict[str, float]] = []
    for k, point in enumerate(points):
        params = params_of(point)
        scores.append({seq: f1_of(windows[seq], params) for seq in SEQUENCES})
        if (k + 1) % 50 == 0:
            print(f"  {k + 1}/{len(points)} parameter sets, {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    shipped = {seq: f1_of(windows[seq], PartitionParams()) for seq in SEQUENCES}
    threshold = {seq: baseline_f1(windows[seq], lambda s: threshold_partition(s, WINDOW_S)) for seq in SEQUENCES}
    floor = {seq: baseline_f1(windows[seq], singletons_partition) for seq in SEQUENCES}
    fits = {}
    for fit_on in SEQUENCES:
        best = max(range(len(points)), key=lambda i, f=fit_on: scores[i][f])  # ties: the earlier point
        other = next(s for s in SEQUENCES if s != fit_on)
        fits[fit_on] = {"params": points[best], "in_sample": scores[best][fit_on], "scored_on": other,
                        "cross": scores[best][other]}
    # how much does the fit sequence pin the other's score down? Every set within TOLERANCE of the
    # fit's best is as good a fit there; their range on the other sequence is what that fit cannot tell
    for fit_on, f in fits.items():
        near = [scores[i][f["scored_on"]] for i in range(len(points))
                if scores[i][fit_on] >= f["in_sample"] - TOLERANCE]
        f["near_best_sets"] = len(near)
        f["near_best_cross_range"] = [min(near), float(np.median(near)), max(near)]
    joint = max(range(len(points)), key=lambda i: scores[i][SEQUENCES[0]] + scores[i][SEQUENCES[1]])
    # the defaults are chosen on both sequences: on each, how far above the honest figure (the fit on
    # the other sequence, scored here) do they score? More than TOLERANCE is in-sample gain
    gap = {seq: shipped[seq] - next(f["cross"] for f in fits.values() if f["scored_on"] == seq) for seq in SEQUENCES}

    lines = [f"grid of {len(points)} parameter sets over {', '.join(keys)}; G-MITRE F1, {WINDOW_S:g} s windows",
             "", "cross-sequence (the figure): fitted on one sequence, scored on the other",
             "| fitted on | scored on | fitted set | threshold | singletons |", "|---|---|---|---|---|"]
    for fit_on, f in fits.items():
        lines.append(f"| {fit_on} | {f['scored_on']} | {f['cross']:.3f} | {threshold[f['scored_on']]:.3f} | "
                     f"{floor[f['scored_on']]:.3f} |")
    lines += ["", f"sets within {TOLERANCE:g} of the fit's best (as good a fit), scored on the other sequence:"]
    for fit_on, f in fits.items():
        lo, med, hi = f["near_best_cross_range"]
        lines.append(f"  fitted on {fit_on}: {f['near_best_sets']} sets, {f['scored_on']} F1 {lo:.3f} .. {hi:.3f} "
                     f"(median {med:.3f})")
    lines += ["", "in-sample (fitted and scored on the same sequence)",
              "| sequence | fitted set | joint fit (both) | shipped defaults | threshold | singletons |",
              "|---|---|---|---|---|---|"]
    for seq in SEQUENCES:
        lines.append(f"| {seq} | {fits[seq]['in_sample']:.3f} | {scores[joint][seq]:.3f} | {shipped[seq]:.3f} | "
                     f"{threshold[seq]:.3f} | {floor[seq]:.3f} |")
    lines += ["", *(f"fitted on {s}: {fits[s]['params']}" for s in SEQUENCES),
              f"joint fit: {points[joint]}",
              "shipped defaults minus the cross-sequence figure (in-sample gain; allowed {:.2f}): {}".format(
                  TOLERANCE, ", ".join(f"{s} {gap[s]:+.3f} ({'ok' if gap[s] <= TOLERANCE else 'too much'})"
                                       for s in SEQUENCES)),
              f"({time.perf_counter() - t0:.0f} s)"]
    print("\n".join(lines))
    if args.json:
        args.json.write_text(json.dumps({"grid": GRID, "fits": fits, "joint": {"params": points[joint],
                                         **scores[joint]}, "shipped": shipped, "threshold": threshold,
                                         "singletons": floor, "shipped_minus_cross": gap}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
