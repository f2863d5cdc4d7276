"""``bt-companion eval-perception --scenario NAME --seeds N [--json]``: LiDAR tracking vs ground truth.

Each episode runs the simulator in LiDAR mode and feeds every scan (10 Hz, in the sensor
frame, as the robot gets it) through the same PeoplePerception the DetectPeople skill
runs; the tracks are scored against the true positions of the people present
(``bt_companion.perception.metrics``: 0.5 m gate, people within 8 m of the sensor).

The robot is driven by a scripted companion that reads the ground truth, so that the
measurement is of perception alone and does not depend on the reasoners or the
controller: it keeps the offset from the companion group's centroid it started with
(rotated with the group's heading), and falls in 1.5 m behind the centroid where that
spot is within 0.8 m of a wall or obstacle. ``--drive static`` leaves the robot where it
starts.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from bt_companion.errors import UserError
from bt_companion.model import VelocityCommand, wrap_angle
from bt_companion.perception.factory import DETECTORS, make_detector
from bt_companion.perception.metrics import TrackingScore, combine
from bt_companion.perception.pipeline import PeoplePerception

TARGETS = {"precision": 0.95, "recall": 0.95, "rmse_m": 0.15, "id_switches_per_episode": 1.0}


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "eval-perception", help="score LiDAR people tracking against the simulator's ground truth"
    )
    parser.add_argument("--scenario", required=True, help="scenario name (sim/scenarios) or YAML path")
    parser.add_argument("--seeds", type=int, default=3, help="episodes, seeds 0..N-1 (default 3)")
    parser.add_argument("--seed-start", type=int, default=0, help="first seed (default 0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--range-m", type=float, default=8.0, help="score people within this range (8)")
    parser.add_argument("--gate-m", type=float, default=0.5, help="track-to-truth match gate (0.5)")
    parser.add_argument("--duration-s", type=float, default=None, help="cut episodes to this length")
    parser.add_argument("--warmup-s", type=float, default=0.5,
                        help="do not score the first seconds, while first tracks are born (0.5)")
    parser.add_argument("--detector", choices=DETECTORS, default="classical", help="people detector")
    parser.add_argument("--weights", default=None, help="checkpoint for --detector learned")
    parser.add_argument("--drive", choices=("follow", "static"), default="follow", help="robot motion")
    parser.set_defaults(func=run)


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


def run_episode(scenario, seed: int, args: argparse.Namespace) -> TrackingScore:
    """One LiDAR episode of ``scenario`` with ``seed``; returns its score."""
    from bt_companion.sim.simulation import SimConfig, Simulation  # pybullet only here

    detector = make_detector(args.detector, weights=args.weights)
    perception = PeoplePerception(detector=detector)
    score = TrackingScore(range_m=args.range_m, gate_m=args.gate_m)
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
            out = perception.process(frame.points, frame.points_t, frame.robot, frame.extrinsic)
            if driver is not None:
                sim.robot.command(driver.command(), sim.t)
            if frame.points_t < args.warmup_s:
                continue
            rot, trans = sim.robot.world_to_odom()
            pp = sim.people
            present = np.flatnonzero(pp.present)
            truth_xy = pp.pos[present] @ rot.T + trans
            truth_ids = np.array(sim.ids)[present]
            score.add(
                np.array([tr.id for tr in out.tracks]),
                np.array([[tr.x, tr.y] for tr in out.tracks]).reshape(-1, 2),
                truth_ids, truth_xy, np.array([out.sensor.x, out.sensor.y]), out.latency_ms,
            )
    return score


def _check(args: argparse.Namespace) -> None:
    if args.seeds < 1:
        raise UserError(f"--seeds must be >= 1, got {args.seeds}")
    for name in ("range_m", "gate_m"):
        if not getattr(args, name) > 0:
            raise UserError(f"--{name.replace('_', '-')} must be > 0, got {getattr(args, name)}")
    if args.duration_s is not None and not args.duration_s > 0:
        raise UserError(f"--duration-s must be > 0, got {args.duration_s}")


def run(args: argparse.Namespace) -> int:
    from bt_companion.sim.scenario import load_scenario

    _check(args)
    scenario = load_scenario(args.scenario)
    make_detector(args.detector, weights=args.weights)  # a bad detector or weights file fails before any episode
    episodes = []
    scores = []
    for seed in range(args.seed_start, args.seed_start + args.seeds):
        score = run_episode(scenario, seed, args)
        scores.append(score)
        episodes.append({"seed": seed, **score.summary()})
        if not args.json:
            print(_line(f"seed {seed}", episodes[-1]), file=sys.stderr)
    pooled = combine(scores)
    meets = {key: _meets(key, pooled[key], goal) for key, goal in TARGETS.items()}
    result = {
        "scenario": scenario.name,
        "seeds": args.seeds,
        "detector": args.detector,
        "range_m": args.range_m,
        "gate_m": args.gate_m,
        **pooled,
        "targets": TARGETS,
        "meets_targets": meets,
        "per_episode": episodes,
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        shown = pooled | {"id_switches": pooled["id_switches_per_episode"],
                          "fragmentations": pooled["fragmentations_per_episode"]}
        print(_line(f"{scenario.name} ({args.seeds} seeds)", shown))
        print("targets met: " + ", ".join(f"{k}={'yes' if v else 'NO'}" for k, v in meets.items()))
    return 0


def _meets(key: str, value: object, goal: float) -> bool:
    """Precision and recall must reach the goal; RMSE and switches must stay under it."""
    if not isinstance(value, (int, float)):
        return False
    return value >= goal if key in ("precision", "recall") else value <= goal


def _fmt(v: object, nd: int = 3) -> str:
    return "-" if v is None else (f"{v:.{nd}f}" if isinstance(v, float) else str(v))


def _line(label: str, s: dict) -> str:
    return (
        f"{label}: precision {_fmt(s['precision'])}  recall {_fmt(s['recall'])}  RMSE {_fmt(s['rmse_m'])} m  "
        f"ID switches {_fmt(s['id_switches'], 2)}  fragmentations {_fmt(s['fragmentations'], 2)}  "
        f"latency p50 {_fmt(s['latency_ms_p50'], 1)} ms p95 {_fmt(s['latency_ms_p95'], 1)} ms"
    )
