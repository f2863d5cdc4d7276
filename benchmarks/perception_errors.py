"""Every false positive and every miss of the people tracker, per scenario and seed, with why.

Replays the tracker on detections recorded by ``benchmarks/record_detections.py`` (same
scans, same pipeline glue as ``PeoplePerception.process``), scores each scan as
``eval-perception`` does (``TrackingScore``: 0.5 m gate, 8 m range, first 0.5 s not
scored) and names the cause of every error:

misses (a person in range no reported track matches):
  * ``not_in_view``   - fewer than 3 returns within 0.35 m of the person: hidden or out of the field of view
  * ``no_detection``  - returns, but no detection within 0.5 m
  * ``unreported``    - a detection within 0.5 m, but no reported track there (a tentative
                        track, a track whose evidence is below the reporting line, or none)
  * ``misassociated`` - a reported track within 0.5 m that the scoring gave to someone else,
                        or the person's own track lags/leads by more than the gate
false positives (a reported track in range matching nobody):
  * ``ghost_near_person`` - within 1 m of a person (a duplicate, a lagging or a hidden-track
                            prediction run off)
  * ``clutter``           - farther than 1 m from everyone (a static thing taken for a person)

Runs of the same (who, cause) in consecutive scans are printed as one event with its
start time and length; the counts are totals of scans.

What-ifs (environment): ``TRACK_MODULE=/path/track.py`` replays another version of the
tracker (before/after on the same detections), ``GAPS_ONLY=1`` flags a detection "seen
through gaps" on its shadowed share alone (the pipeline before ``StaticGround``; episodes
recorded without cells always do), ``HIDDEN_FRAC=1.1`` flags none.

Usage::

    python benchmarks/perception_errors.py --cache /tmp/perc_cache --scenario s2_obstacles --seeds 0 1 \
        --detector classical [--events] [--tracker key=value ...]
"""

from __future__ import annotations

import argparse
import os
import pickle
import sys
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from bt_companion.perception.metrics import TrackingScore, combine, gated_assignment
from bt_companion.perception.pipeline import HIDDEN_FRAC as _HF
from bt_companion.perception.pipeline import StaticGround, seen_through_gaps
from bt_companion.perception.track import PeopleTracker, TrackerConfig
from bt_companion.perception.types import Detection, DetectionResult

# what-ifs: HIDDEN_FRAC=1.1 gives every detection walking credit, seen through gaps or not
HIDDEN_FRAC = float(os.environ.get("HIDDEN_FRAC", _HF))

if os.environ.get("TRACK_MODULE"):  # compare against another version of the tracker (a file path)
    import importlib.util

    _spec = importlib.util.spec_from_file_location("_other_track", os.environ["TRACK_MODULE"])
    assert _spec is not None and _spec.loader is not None
    _mod = importlib.util.module_from_spec(_spec)
    sys.modules["_other_track"] = _mod
    _spec.loader.exec_module(_mod)
    PeopleTracker, TrackerConfig = _mod.PeopleTracker, _mod.TrackerConfig  # type: ignore[misc]

WARMUP_S = 0.5


def replay(data: dict, detector: str, cfg: TrackerConfig, events: list | None = None
           ) -> tuple[TrackingScore, Counter]:
    """Run the tracker over one recorded episode; return its score and the error causes (scans)."""
    tracker = PeopleTracker(cfg)
    static = StaticGround()
    score = TrackingScore()
    causes: Counter = Counter()
    for scan in data["scans"]:
        d = scan["dets"][detector]
        sensor_xy = scan["sensor"][:2]
        if "cells" in scan and not os.environ.get("GAPS_ONLY"):  # the pipeline's test, on the recorded cells
            obst, cells = scan["cells"][detector]
            result = DetectionResult(
                detections=tuple(Detection(x=r[0], y=r[1], score=r[2], hidden_frac=r[3]) for r in d),
                obstacles=np.asarray(obst, dtype=float), detection_cells=tuple(np.asarray(c, float) for c in cells))
            hidden = seen_through_gaps(result, static, scan["t"])
        else:  # recorded without cells: the gaps alone
            hidden = d[:, 3] > HIDDEN_FRAC
        tracks = tracker.step(scan["t"], d[:, :2], sensor_xy, d[:, 2], hidden)
        if scan["t"] < WARMUP_S:
            continue
        t_ids = np.array([tr.id for tr in tracks])
        t_xy = np.array([[tr.x, tr.y] for tr in tracks]).reshape(-1, 2)
        g_xy, g_ids = scan["truth_xy"], scan["truth_ids"]
        score.add(t_ids, t_xy, g_ids, g_xy, sensor_xy)
        pairs = gated_assignment(g_xy, t_xy, score.gate_m)
        m_truth = {r: c for r, c, _ in pairs}
        m_track = {c for _, c, _ in pairs}
        g_in = np.hypot(*(g_xy - sensor_xy).T) <= score.range_m
        t_in = np.hypot(*(t_xy - sensor_xy).T) <= score.range_m if len(t_xy) else np.zeros(0, bool)
        internal = {tr.id: tr for tr in tracker._tracks}
        for i in np.flatnonzero(g_in):
            if i in m_truth:
                continue
            p = g_xy[i]
            dd = np.hypot(*(d[:, :2] - p).T) if len(d) else np.zeros(0)
            td = np.hypot(*(t_xy - p).T) if len(t_xy) else np.zeros(0)
            near_any = [tr for tr in tracker._tracks if np.hypot(*(tr.x[:2] - p)) < 0.5]
            if scan["truth_returns"][i] < 3 and not (dd < 0.5).any():
                why = "not_in_view"
            elif not (dd < 0.5).any():
                why = "no_detection"
            elif (td < 0.5).any():
                why = "misassociated"
            else:
                why = "unreported"
            detail = ""
            if near_any:
                tr = min(near_any, key=lambda tr: np.hypot(*(tr.x[:2] - p)))
                detail = (f"track {tr.id} conf={tr.confirmed} person={tr.person} ev={tr.evidence:.1f} "
                          f"occ={tr.occluded} v={np.hypot(*tr.x[2:]):.2f}")
            if len(dd):
                j = int(np.argmin(dd))
                detail += f" det {dd[j]:.2f}m s={d[j, 2]:.2f} hid={d[j, 3]:.2f}"
            causes["miss:" + why] += 1
            if events is not None:
                events.append((scan["t"], f"miss P{int(g_ids[i])}", why, detail,
                               f"returns={scan['truth_returns'][i]} v={np.hypot(*scan['truth_v'][i]):.2f}"))
        for c in np.flatnonzero(t_in):
            if c in m_track:
                continue
            dist = np.hypot(*(g_xy - t_xy[c]).T) if len(g_xy) else np.array([np.inf])
            why = "ghost_near_person" if dist.min() < 1.0 else "clutter"
            causes["fp:" + why] += 1
            fp_tr = internal.get(int(t_ids[c]))
            if events is not None and fp_tr is not None:
                near_p = int(g_ids[int(np.argmin(dist))]) if len(g_xy) else -1
                events.append((scan["t"], f"fp T{fp_tr.id}", why,
                               f"ev={fp_tr.evidence:.1f} occ={fp_tr.occluded} "
                               f"coast={scan['t'] - fp_tr.last_hit_t:.1f}s v={np.hypot(*fp_tr.x[2:]):.2f}",
                               f"nearest P{near_p} {dist.min():.2f}m at ({t_xy[c, 0]:.1f},{t_xy[c, 1]:.1f})"))
    return score, causes


def print_events(events: list) -> None:
    """Consecutive scans with the same (who, cause) folded into one line."""
    runs: dict[tuple[str, str], list[Any]] = {}
    out = []
    last_t: dict[tuple[str, str], float] = {}
    for t, who, why, detail, extra in events:
        key = (who, why)
        if key in runs and t - last_t[key] <= 0.15:
            runs[key][1] = t
            runs[key][2] += 1
        else:
            if key in runs:
                out.append(runs[key])
            runs[key] = [t, t, 1, who, why, detail, extra]
        last_t[key] = t
    out.extend(runs.values())
    for start, end, n, who, why, detail, extra in sorted(out):
        print(f"    t={start:5.1f}-{end:5.1f} ({n:3d} scans) {who:8s} {why:17s} {detail} | {extra}")


def parse_overrides(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        k, v = item.split("=", 1)
        out[k] = int(v) if v.lstrip("-").isdigit() else float(v)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", type=Path, required=True)
    ap.add_argument("--scenario", nargs="+", required=True)
    ap.add_argument("--seeds", nargs="+", type=int, default=list(range(6)))
    ap.add_argument("--detector", nargs="+", default=["classical"])
    ap.add_argument("--events", action="store_true", help="print every error event")
    ap.add_argument("--tracker", nargs="*", default=[], help="tracker overrides key=value")
    args = ap.parse_args()
    cfg = TrackerConfig.from_dict(parse_overrides(args.tracker))
    for sc in args.scenario:
        for det in args.detector:
            scores = []
            total: Counter = Counter()
            per_seed: dict[int, Counter] = defaultdict(Counter)
            for seed in args.seeds:
                path = args.cache / f"{sc}_{seed}.pkl"
                if not path.exists():
                    continue
                with open(path, "rb") as f:
                    data = pickle.load(f)
                events: list | None = [] if args.events else None
                s, causes = replay(data, det, cfg, events)
                scores.append(s)
                total.update(causes)
                per_seed[seed] = causes
                if args.events:
                    sm = s.summary()
                    print(f"  {sc} seed {seed} {det}: P {sm['precision']:.3f} R {sm['recall']:.3f} "
                          f"IDsw {sm['id_switches']} {dict(causes)}")
                    print_events(events or [])
            if not scores:
                continue
            c = combine(scores)
            print(f"{sc:20s} {det:9s} n={len(scores)} P {c['precision']:.4f} R {c['recall']:.4f} "
                  f"RMSE {c['rmse_m']:.3f} IDsw/ep {c['id_switches_per_episode']:.2f}  {dict(sorted(total.items()))}")


if __name__ == "__main__":
    main()
