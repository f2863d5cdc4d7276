"""``bt-companion eval-perception --scenario NAME... --seeds N [--detector D...] [--json]``: LiDAR tracking vs truth.

Each episode runs the simulator in LiDAR mode and feeds every scan (10 Hz, in the sensor
frame, as the robot gets it) through the same PeoplePerception the DetectPeople skill
runs; the tracks are scored against the true positions of the people present
(``bt_companion.perception.metrics``: 0.5 m gate, people within 8 m of the sensor).

Several detectors (``--detector classical learned``) are compared on the *same* scans: one
simulation per episode, one PeoplePerception (detector and tracker of its own) per
detector, each fed every scan. That is possible because the robot is driven by a scripted
companion that reads the ground truth, never the tracks, so the measurement is of
perception alone and does not depend on the reasoners, the controller or the detector:
it keeps the offset from the companion group's centroid it started with (rotated with
the group's heading), and falls in 1.5 m behind the centroid where that spot is within
0.8 m of a wall or obstacle. ``--drive static`` leaves the robot where it starts. The
detectors take turns going first from scan to scan, so that neither is always timed with
the caches the other warmed.

Targets (``meets_targets``): the general floor ``TARGETS`` (precision and recall >= 0.95,
RMSE <= 0.15 m, <= 1 ID switch per episode) holds for every scenario; the paper's
scenarios (s1-s5), where perception has no excuse, are held to ``PAPER_TARGETS`` (issue
15: P/R >= 0.99, RMSE <= 0.10 m, <= 1 ID switch per episode). The JSON says which applied
(``targets_for``).

Output: a table, one line per scenario and detector (per-episode lines go to stderr).
``--json`` with one scenario prints one object whose top-level keys are the first
detector's (as before several detectors could be given), plus ``detectors``: every
detector's pooled result with its ``meets_targets``; with several scenarios, ``{"scenarios":
[one such object per scenario]}``. Times: ``detector_ms_*`` is the detector's ``detect``
call alone, ``latency_ms_*`` the whole of ``PeoplePerception.process`` (transform, detect,
track).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bt_companion.errors import UserError, did_you_mean
from bt_companion.model import Pose2D, VelocityCommand, wrap_angle
from bt_companion.perception import factory
from bt_companion.perception.metrics import TrackingScore, combine
from bt_companion.perception.pipeline import PeoplePerception
from bt_companion.perception.types import DetectionResult, Detector

#: The general floor, for every scenario.
TARGETS = {"precision": 0.95, "recall": 0.95, "rmse_m": 0.15, "id_switches_per_episode": 1.0}
#: The paper's scenarios (issue 15's must-show: P/R >= 0.99, RMSE <= 0.1 m, <= 1 ID switch per episode).
PAPER_TARGETS = {"precision": 0.99, "recall": 0.99, "rmse_m": 0.10, "id_switches_per_episode": 1.0}


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "eval-perception", help="score LiDAR people tracking against the simulator's ground truth"
    )
    parser.add_argument("--scenario", required=True, nargs="+", metavar="NAME|FILE",
                        help="one or more scenarios (names from sim/scenarios, or YAML paths)")
    parser.add_argument("--seeds", type=int, default=3, help="episodes, seeds 0..N-1 (default 3)")
    parser.add_argument("--seed-start", type=int, default=0, help="first seed (default 0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--range-m", type=float, default=8.0, help="score people within this range (8)")
    parser.add_argument("--gate-m", type=float, default=0.5, help="track-to-truth match gate (0.5)")
    parser.add_argument("--duration-s", type=float, default=None, help="cut episodes to this length")
    parser.add_argument("--warmup-s", type=float, default=0.5,
                        help="do not score the first seconds, while first tracks are born (0.5)")
    parser.add_argument("--detector", nargs="+", default=["classical"], metavar="NAME",
                        help=f"one or more people detectors ({', '.join(factory.DETECTORS)}), run on the same "
                             f"scans and printed side by side (default classical)")
    parser.add_argument("--weights", default=None,
                        help="checkpoint for the learned detector (default: the shipped weights)")
    parser.add_argument("--drive", choices=("follow", "static"), default="follow", help="robot motion")
    parser.set_defaults(func=run)


def targets_for(scenario_name: str) -> tuple[dict[str, float], str]:
    """The targets a scenario is held to, and which table they come from (module docstring)."""
    from bt_companion.sim.bench import PAPER_SCENARIOS

    if scenario_name in PAPER_SCENARIOS:
        return PAPER_TARGETS, "paper"
    return TARGETS, "floor"


def _static_clearance(geometry, p: np.ndarray) -> float:
    """Distance from p to the nearest wall or obstacle outline of the sim world."""
    best = math.inf
    seg = geometry.segments
    if len(seg):
        a, b = seg[:, :2], seg[:, 2:]
        ab = b - a
        t = np.clip(((p - a) * ab).sum(axis=1) / np.maximum((ab * ab).sum(axis=1), 1e-12), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(a + t[:, None] * ab - p, axis=1).min()))
    if len(geometry.circles):
        c = geometry.circles
        best = min(best, float((np.linalg.norm(c[:, :2] - p, axis=1) - c[:, 2]).min()))
    return best


class _Companion:
    """Ground-truth follower that keeps the robot beside (or behind) the companion group."""

    def __init__(self, sim) -> None:
        self.sim = sim
        self.heading = 0.0
        c, _ = self._group()
        robot = np.array([sim.robot.x, sim.robot.y])
        self.offset = (robot - c) if c is not None else np.array([0.0, -1.5])

    def _group(self) -> tuple[np.ndarray | None, np.ndarray]:
        sim = self.sim
        members = sorted(sim.companions())
        if not members:
            return None, np.zeros(2)
        idx = [sim.people.index[m] for m in members]
        return sim.people.pos[idx].mean(axis=0), sim.people.vel[idx].mean(axis=0)

    def command(self) -> VelocityCommand:
        sim = self.sim
        c, v = self._group()
        if c is None:
            return VelocityCommand.zero()
        if float(np.hypot(*v)) > 0.3:
            self.heading = math.atan2(v[1], v[0])
        ch, sh = math.cos(self.heading), math.sin(self.heading)
        rot = np.array([[ch, -sh], [sh, ch]])
        local = self.offset @ rot  # offset in the group frame: (along, across)
        target = c - 1.5 * np.array([ch, sh])  # behind the group: the fallback
        for frac in (1.0, 0.75, 0.5, 0.25):  # widest side offset that stays clear, now and ahead
            cand = c + rot @ np.array([local[0], frac * local[1]])
            if all(_static_clearance(sim.world.geometry, cand + v * ahead) >= 0.8 for ahead in (0.0, 1.5, 3.0)):
                target = cand
                break
        robot = np.array([sim.robot.x, sim.robot.y])
        vel = v + 1.0 * (target - robot)
        speed = float(np.hypot(*vel))
        if speed > 1.4:
            vel *= 1.4 / speed
        yaw = sim.robot.yaw
        wz = 2.0 * wrap_angle(self.heading - yaw)
        cy, sy = math.cos(yaw), math.sin(yaw)
        return VelocityCommand(vx=cy * vel[0] + sy * vel[1], vy=-sy * vel[0] + cy * vel[1], wz=wz)


class _TimedDetector:
    """A detector that remembers how long its last ``detect`` call took (ms), for the per-detector time."""

    def __init__(self, inner: Detector) -> None:
        self.inner = inner
        self.name = inner.name
        self.last_ms: float | None = None

    def detect(self, points: np.ndarray, sensor: Pose2D, sensor_z_m: float = 0.4) -> DetectionResult:
        start = time.perf_counter()
        result = self.inner.detect(points, sensor, sensor_z_m=sensor_z_m)
        self.last_ms = (time.perf_counter() - start) * 1000.0
        return result


@dataclass
class _Lane:
    """One detector's perception (its own tracker) and its score over an episode."""

    timer: _TimedDetector
    perception: PeoplePerception
    score: TrackingScore


def _weights_for(name: str, args: argparse.Namespace) -> str | Path | None:
    """The checkpoint detector ``name`` loads: ``--weights``, else the shipped one, for ``learned`` only."""
    if name != "learned":
        return None
    if args.weights:
        return args.weights
    shipped = getattr(factory, "default_weights_path", None)
    if shipped is None:
        raise UserError("--detector learned needs --weights FILE (a checkpoint; no shipped weights in this install)")
    return shipped()


def build_detectors(args: argparse.Namespace) -> dict[str, Detector]:
    """One fresh detector per ``--detector`` name (a bad name or checkpoint is a one-line error)."""
    return {name: factory.make_detector(name, weights=_weights_for(name, args)) for name in args.detector}


def run_episode(scenario, seed: int, args: argparse.Namespace) -> dict[str, TrackingScore]:
    """One LiDAR episode of ``scenario`` with ``seed``, every detector on the same scans; a score each."""
    from bt_companion.sim.simulation import SimConfig, Simulation  # pybullet only here

    lanes: dict[str, _Lane] = {}
    for name, detector in build_detectors(args).items():
        timer = _TimedDetector(detector)
        lanes[name] = _Lane(timer, PeoplePerception(detector=timer),
                            TrackingScore(range_m=args.range_m, gate_m=args.gate_m))
    order = list(lanes)
    duration = scenario.duration_s if args.duration_s is None else min(args.duration_s, scenario.duration_s)
    with Simulation(scenario, seed, SimConfig(perception="lidar")) as sim:
        driver = _Companion(sim) if args.drive == "follow" else None
        period = 1.0 / sim.config.lidar.rate_hz
        k = 0
        while k * period <= duration + 1e-9:
            sim.advance_to(k * period)
            k += 1
            frame = sim.sensor_frame()
            if frame.points is None or frame.points_t is None:
                continue
            outs = {}
            for name in order[k % len(order):] + order[:k % len(order)]:  # take turns going first
                outs[name] = lanes[name].perception.process(frame.points, frame.points_t, frame.robot,
                                                            frame.extrinsic)
            if driver is not None:
                sim.robot.command(driver.command(), sim.t)
            if frame.points_t < args.warmup_s:
                continue
            rot, trans = sim.robot.world_to_odom()
            pp = sim.people
            present = np.flatnonzero(pp.present)
            truth_xy = pp.pos[present] @ rot.T + trans
            truth_ids = np.array(sim.ids)[present]
            for name, lane in lanes.items():
                out = outs[name]
                lane.score.add(
                    np.array([tr.id for tr in out.tracks]),
                    np.array([[tr.x, tr.y] for tr in out.tracks]).reshape(-1, 2),
                    truth_ids, truth_xy, np.array([out.sensor.x, out.sensor.y]), out.latency_ms,
                    lane.timer.last_ms,
                )
    return {name: lane.score for name, lane in lanes.items()}


def _check(args: argparse.Namespace) -> None:
    if args.seeds < 1:
        raise UserError(f"--seeds must be >= 1, got {args.seeds}")
    for name in ("range_m", "gate_m"):
        if not getattr(args, name) > 0:
            raise UserError(f"--{name.replace('_', '-')} must be > 0, got {getattr(args, name)}")
    if args.duration_s is not None and not args.duration_s > 0:
        raise UserError(f"--duration-s must be > 0, got {args.duration_s}")
    seen: set[str] = set()
    for name in args.detector:
        if name not in factory.DETECTORS:
            raise UserError(f"--detector: unknown detector '{name}'{did_you_mean(name, factory.DETECTORS)}; "
                            f"choose from {', '.join(factory.DETECTORS)}")
        if name in seen:
            raise UserError(f"--detector: '{name}' is given twice")
        seen.add(name)
    if args.weights is not None and "learned" not in args.detector:
        raise UserError(f"--weights is for --detector learned (got --detector {' '.join(args.detector)})")
    if args.weights is not None and not Path(args.weights).is_file():
        raise UserError(f"--weights: no such file: {args.weights}")


def evaluate(scenario, args: argparse.Namespace) -> dict[str, Any]:
    """Every seed of one scenario with every detector: the result object the module docstring describes."""
    names = list(args.detector)
    targets, table = targets_for(scenario.name)
    per_episode: dict[str, list[dict[str, Any]]] = {n: [] for n in names}
    scores: dict[str, list[TrackingScore]] = {n: [] for n in names}
    for seed in range(args.seed_start, args.seed_start + args.seeds):
        for name, score in run_episode(scenario, seed, args).items():
            scores[name].append(score)
            per_episode[name].append({"seed": seed, **score.summary()})
            if not args.json:
                print(_episode_line(f"{scenario.name} seed {seed} {name}", per_episode[name][-1]), file=sys.stderr)
    detectors: dict[str, dict[str, Any]] = {}
    for name in names:
        pooled = combine(scores[name])
        detectors[name] = {**pooled, "meets_targets": meets(pooled, targets), "per_episode": per_episode[name]}
    first = names[0]
    head = {k: v for k, v in detectors[first].items() if k not in ("meets_targets", "per_episode")}
    return {
        "scenario": scenario.name,
        "seeds": args.seeds,
        "detector": first,
        "range_m": args.range_m,
        "gate_m": args.gate_m,
        **head,
        "targets": targets,
        "targets_table": table,
        "meets_targets": detectors[first]["meets_targets"],
        "per_episode": per_episode[first],
        "detectors": detectors,
    }


def run(args: argparse.Namespace) -> int:
    from bt_companion.sim.scenario import load_scenario

    _check(args)
    scenarios = [load_scenario(s) for s in args.scenario]  # every file is checked before any episode
    build_detectors(args)  # a bad detector or weights file fails before any episode
    results = [evaluate(sc, args) for sc in scenarios]
    if args.json:
        print(json.dumps(results[0] if len(results) == 1 else {"scenarios": results}, indent=2))
    else:
        print(table(results))
    return 0


def meets(pooled: dict[str, Any], targets: dict[str, float]) -> dict[str, bool]:
    """Per target: precision and recall must reach it; RMSE and switches must stay at or under it."""
    return {key: _meets(key, pooled.get(key), goal) for key, goal in targets.items()}


def _meets(key: str, value: object, goal: float) -> bool:
    if not isinstance(value, (int, float)):
        return False
    return value >= goal if key in ("precision", "recall") else value <= goal


def _fmt(v: object, nd: int = 3) -> str:
    return "-" if v is None else (f"{v:.{nd}f}" if isinstance(v, float) else str(v))


def _episode_line(label: str, s: dict) -> str:
    return (
        f"{label}: precision {_fmt(s['precision'])}  recall {_fmt(s['recall'])}  RMSE {_fmt(s['rmse_m'])} m  "
        f"ID switches {_fmt(s['id_switches'], 2)}  fragmentations {_fmt(s['fragmentations'], 2)}  "
        f"detector p50 {_fmt(s['detector_ms_p50'], 1)} ms  scan p50 {_fmt(s['latency_ms_p50'], 1)} ms"
    )


_COLUMNS = (  # header, key, decimals
    ("precision", "precision", 3), ("recall", "recall", 3), ("RMSE m", "rmse_m", 3),
    ("ID sw/ep", "id_switches_per_episode", 2), ("frag/ep", "fragmentations_per_episode", 2),
    ("detect ms p50", "detector_ms_p50", 1), ("scan ms p50", "latency_ms_p50", 1),
)


def table(results: list[dict[str, Any]]) -> str:
    """One aligned line per scenario and detector, with the targets each misses."""
    rows = [["scenario", "detector", "seeds", *(h for h, _, _ in _COLUMNS), "targets"]]
    for res in results:
        for name, d in res["detectors"].items():
            missed = [k for k, ok in d["meets_targets"].items() if not ok]
            verdict = f"met ({res['targets_table']})" if not missed else f"NOT met ({res['targets_table']}): " \
                + ", ".join(missed)
            rows.append([res["scenario"], name, str(res["seeds"]), *(_fmt(d[k], nd) for _, k, nd in _COLUMNS),
                         verdict])
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    lines = []
    for r in rows:
        cells = [c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(r[:-1], widths, strict=True))]
        lines.append("  ".join([*cells, r[-1]]).rstrip())
    return "\n".join(lines)
