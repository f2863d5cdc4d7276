"""``bt-companion replay LOG [--tree T]``: run an episode again from its decision log; same decisions?

The log's header names the scenario, seed, tree, perception, rate, faults and run config. The
episode is run again with every non-geometric reasoner profile (a VLM) replaced by its
recorded answers, each released after the delay it took in the recorded run, so the re-run
needs no model, no network and no key. The geometric reasoner, perception and control are run
for real. The new decisions are compared with the recorded ones line by line, and the first
divergence is printed (exit 1), or ``identical`` (exit 0).

Compared: each line's time, kind and content (members, cells, reasons, sources, membership
changes, gate rules and commands, stop reasons). Not compared: who produced an answer and its
measured latency (a replayed answer says ``replay`` and its latency is the recorded delay) and
the model's reasoning text, which the replay copies. ``--tree`` runs another tree on the same
episode: where it first decides differently is the point of the comparison.

``bt-companion replay BAG --tree T`` runs a tree offline on a robot's recorded rosbag2 (a
directory with ``metadata.yaml``, or its ``.mcap``/``.db3`` file; ``sim --bag`` writes one), as
the ROS node would have run it on the robot: the clouds of ``--points-topic`` and the odometry of
``--odom-topic`` (defaults ``points``, ``odom``) as they were received, the robot pose taken from
that odometry, the LiDAR mount from the bag's ``/tf_static`` (else ``--mount``), ticks at
``--rate-hz`` on the bag's time, every command through the command gate
(``bt_companion/ros/bag_io.py``). It writes into ``--out`` (default: beside the bag,
``<bag>_replay``): ``decisions.jsonl`` (the decision log, as the node writes it), ``commands.csv``
(``t,vx,vy,wz``: what the node would have sent) and ``plot.png`` (the robot's path and the
tracks top-down in odom, the group's members bold; the commands over time, with the bag's own
``cmd_vel`` under them, wide and grey, when it has one).
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path
from typing import Any

IGNORED = ("backend", "latency_s", "reasoning", "profile")


BAG_DEFAULTS: dict[str, Any] = {"points_topic": "points", "odom_topic": "odom", "cmd_topic": "cmd_vel",
                                "out": None, "rate_hz": 10.0, "config": None, "mount": None}
DEFAULT_BAG_TREE = "companion"


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("replay", help="run an episode again from its decisions.jsonl and compare, "
                                                  "or run a tree on a recorded bag")
    parser.add_argument("log", metavar="LOG|BAG",
                        help="a decisions.jsonl written by sim --record or --decisions, or a rosbag2 (directory, "
                             ".mcap or .db3)")
    parser.add_argument("--tree", help="run this tree instead of the recorded one (a bag: default companion)")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")
    parser.add_argument("--recorded", metavar="PROFILE", action="append", default=[],
                        help="feed this profile's recorded answers even if it is geometric (repeatable)")
    bag = parser.add_argument_group("replaying a bag")
    bag.add_argument("--points-topic", default=None, metavar="TOPIC",
                     help="sensor_msgs/PointCloud2 topic (default points)")
    bag.add_argument("--odom-topic", default=None, metavar="TOPIC", help="nav_msgs/Odometry topic (default odom)")
    bag.add_argument("--cmd-topic", default=None, metavar="TOPIC",
                     help="the recorded commands, drawn beside the replayed ones if present (default cmd_vel)")
    bag.add_argument("--out", default=None, metavar="DIR", help="where the outputs go (default: <bag>_replay)")
    bag.add_argument("--rate-hz", type=float, default=None, help="tree tick rate on the bag's time (default 10)")
    bag.add_argument("--config", default=None, metavar="FILE", help="run configuration YAML (safety, reasoners)")
    bag.add_argument("--mount", type=float, nargs=4, default=None, metavar=("X", "Y", "Z", "YAW"),
                     help="the LiDAR mount on the base when the bag has no /tf_static for it "
                          "(default 0 0 0.4 0, the node's)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from bt_companion.errors import UserError
    from bt_companion.ros.bag_io import is_bag

    log_path = Path(args.log)
    bag_flags = [f"--{k.replace('_', '-')}" for k in BAG_DEFAULTS if getattr(args, k, None) is not None]
    if is_bag(log_path) or log_path.is_dir() or log_path.suffix in (".mcap", ".db3"):
        if args.recorded:
            raise UserError(f"{log_path}: --recorded feeds a decision log's answers; a bag has none")
        opts = {k: (getattr(args, k) if getattr(args, k) is not None else d) for k, d in BAG_DEFAULTS.items()}
        result = replay_bag(log_path, tree=args.tree or DEFAULT_BAG_TREE, points_topic=opts["points_topic"],
                            odom_topic=opts["odom_topic"], cmd_topic=opts["cmd_topic"], out=opts["out"],
                            rate_hz=opts["rate_hz"], config=opts["config"], mount=opts["mount"])
        if args.json:
            print(json.dumps(result))
        else:
            print(f"replayed {result['bag']} with tree {result['tree']}: {result['ticks']} ticks over "
                  f"{result['duration_s']:.1f} s, {result['decision_count']} decisions, {result['command_count']} "
                  f"commands")
            for key in ("decisions", "commands", "plot"):
                print(f"  {key}: {result[key]}")
            for topic, n in result["dropped"].items():
                print(f"  dropped {n} messages on {topic} (first: {result['dropped_first'][topic]})")
        return 0
    if bag_flags:
        raise UserError(f"{log_path}: {', '.join(bag_flags)} {'is' if len(bag_flags) == 1 else 'are'} for a bag, "
                        "not for a decision log")
    if not log_path.is_file():
        raise UserError(f"{log_path}: no such decision log")
    try:
        result = replay(log_path, tree=args.tree, recorded_profiles=tuple(args.recorded))
    except ValueError as exc:
        raise UserError(str(exc)) from None
    if args.json:
        print(json.dumps(result))
    elif result["identical"]:
        print(f"identical ({result['decisions']} decisions)")
    else:
        d = result["divergence"]
        print(f"diverged at decision {d['index']} (log line {d['index'] + 2}):")
        print(f"  recorded: {json.dumps(d['recorded'])}")
        print(f"  replayed: {json.dumps(d['replayed'])}")
    return 0 if result["identical"] else 1


def replay(log_path: Path, tree: str | None = None, recorded_profiles: tuple[str, ...] = ()) -> dict[str, Any]:
    """Re-run the logged episode; the first divergence of the decisions, or identical.

    ``recorded_profiles``: profiles whose recorded answers are fed even though they are geometric
    (every non-geometric profile's are).
    """
    from bt_companion.decisions import DecisionLog, read_decisions
    from bt_companion.errors import UserError
    from bt_companion.reasoning.replay import ReplayFilter, outcomes_from_log
    from bt_companion.sim.runner import run_episode
    from bt_companion.sim.scenario import load_scenario

    entries = read_decisions(log_path)
    if not entries or entries[0]["kind"] != "episode":
        raise UserError(f"{log_path}:1: not an episode's decision log (its first line must be kind 'episode')")
    header, recorded = entries[0], entries[1:]
    config = dict(header.get("config") or {})
    profiles = dict(config.get("reasoners") or {})
    replayed = {name: p for name, p in profiles.items()
                if isinstance(p, dict) and (p.get("backend") != "geometric" or name in recorded_profiles)}
    # a replayed profile runs as the geometric backend with its worker settings, its answers replaced
    config["reasoners"] = {**profiles, **{name: _as_replayed(config, name) for name in replayed}}
    if not profiles:
        config.pop("reasoners", None)
    flt = ReplayFilter({name: outcomes_from_log(recorded, name) for name in replayed})
    scenario_file = header.get("scenario_file") or ""
    scenario = load_scenario(scenario_file if scenario_file and Path(scenario_file).is_file()
                             else str(header["scenario"]))
    result = run_episode(
        scenario, tree or str(header["tree"]), int(header["seed"]), str(header.get("perception", "oracle")),
        rate_hz=float(header.get("rate_hz", 10.0)), config=config, duration_s=header.get("duration_s"),
        faults=header.get("faults_file"), gate=bool(header.get("gate", True)),
        decisions=(log := DecisionLog(None)), reasoner_filter=flt,
    )
    labels = {f"{name}:geometric": f"{name}:{p.get('backend')}" for name, p in replayed.items()}
    del result
    new = [_comparable(e, labels) for e in log.entries[1:]]
    old = [_comparable(e, {}) for e in recorded]
    for i, (a, b) in enumerate(zip(old, new, strict=False)):
        if a != b:
            return {"identical": False, "decisions": len(old), "divergence": {"index": i, "recorded": a, "replayed": b}}
    if len(old) != len(new):
        i = min(len(old), len(new))
        return {"identical": False, "decisions": len(old),
                "divergence": {"index": i, "recorded": old[i] if i < len(old) else None,
                               "replayed": new[i] if i < len(new) else None}}
    return {"identical": True, "decisions": len(old)}


def _as_replayed(config: dict[str, Any], name: str) -> dict[str, Any]:
    """The profile as the replay runs it: the geometric backend with the run's worker settings.

    The settings are the *resolved* ones (a backend's own default deadline and period, the
    deadline a latency model widened), not only those the profile wrote: a replay with the
    geometric backend's defaults would abandon answers the run waited for.
    """
    from bt_companion.reasoning.profiles import resolve_profile

    resolved = resolve_profile(config, name)
    keep: dict[str, Any] = {"deadline_s": resolved.deadline_s, "period_s": resolved.period_s, "seed": resolved.seed}
    if resolved.max_age_s is not None:
        keep["max_age_s"] = resolved.max_age_s
    return {"backend": "geometric", **keep}


def _comparable(entry: dict[str, Any], labels: dict[str, str]) -> dict[str, Any]:
    out = {k: v for k, v in entry.items() if k not in IGNORED}
    source = out.get("source")
    if isinstance(source, str):
        out["source"] = labels.get(source, source)
    return out


# --------------------------------------------------------------------------- a bag


class _TreeWatch:
    """Post-tick hook: where the tree's tracks were and who it held to be the group, tick by tick."""

    def __init__(self) -> None:
        self.rows: list[tuple[float, int, float, float, bool]] = []  # t, track id, x, y (odom), in the group

    def __call__(self, runtime: Any) -> None:
        from bt_companion.model import Group, Track

        tracks = runtime.blackboard_get("/tracks")
        group = runtime.blackboard_get("/group")
        members = group.members if isinstance(group, Group) else frozenset()
        now = runtime.context.clock.now()
        if isinstance(tracks, tuple):
            self.rows.extend((now, tr.id, tr.x, tr.y, tr.id in members) for tr in tracks if isinstance(tr, Track))


def replay_bag(path: Path, *, tree: str, points_topic: str = "points", odom_topic: str = "odom",
               cmd_topic: str | None = "cmd_vel", out: str | Path | None = None, rate_hz: float = 10.0,
               config: str | Path | None = None, mount: list[float] | None = None) -> dict[str, Any]:
    """Run ``tree`` on the bag at ``path`` as the ROS node would have (module docstring); the outputs' summary."""
    import math

    import py_trees

    from bt_companion.commands import output_dir
    from bt_companion.config import load_run_config
    from bt_companion.control.gate import gate_io
    from bt_companion.decisions import SERVICE_KEY, DecisionLog
    from bt_companion.errors import UserError
    from bt_companion.io import SensorExtrinsic
    from bt_companion.ros import bag_io
    from bt_companion.tree import Context, Runtime, load_tree

    if not (math.isfinite(rate_hz) and 0.5 <= rate_hz <= 100):
        raise UserError(f"--rate-hz must be in 0.5..100, got {rate_hz}")
    if mount is not None and not all(math.isfinite(v) for v in mount):
        raise UserError(f"--mount: {mount} is not four finite numbers")
    run_config = load_run_config(config)
    loaded = load_tree(tree)  # a bad tree is an error before the bag is read
    bag = bag_io.open_bag(path, points_topic, odom_topic, cmd_topic)
    try:
        base = bag_io.first_message(bag, bag.odom).child_frame_id or "base_link"
        frame = bag_io.first_message(bag, bag.points).header.frame_id
        extrinsic = bag_io.mount_of(bag, frame, base)
        mount_source = f"/tf_static {base} -> {frame}"
        if extrinsic is None:
            extrinsic = SensorExtrinsic(*mount) if mount is not None else SensorExtrinsic()
            mount_source = "--mount" if mount is not None else "default (the node's sensor_x/y/z/yaw)"
        out_dir = output_dir(out if out is not None else path.parent / f"{path.stem}_replay")
        py_trees.blackboard.Blackboard.clear()  # process-global: start clean, as an episode does
        robot = bag_io.BagIO(bag, extrinsic)
        clock = bag_io.BagClock(robot)
        io = gate_io(robot, run_config, clock)  # the node's gate, with the same run config's limits
        log = DecisionLog(out_dir / "decisions.jsonl")
        log.record(clock.now(), "episode", replay=True, bag=str(path), tree=tree, rate_hz=rate_hz,
                   points_topic=bag.points[0].topic, odom_topic=bag.odom[0].topic, config=str(config or ""),
                   mount=[extrinsic.x, extrinsic.y, extrinsic.z, extrinsic.yaw])
        io.decisions = log
        context = Context(io=io, clock=clock, config=run_config)
        context.services[SERVICE_KEY] = log
        runtime = Runtime(tree=loaded, context=context, rate_hz=rate_hz)
        runtime.post_tick.append(io.post_tick)
        watch = _TreeWatch()
        runtime.post_tick.append(watch)
        clock.every(min(0.05, io.gate.config.command_timeout_s / 4), io.monitor)  # the node's monitor timer
        try:
            stats = runtime.run(duration_s=(bag.end_ns - bag.start_ns) / 1e9)
        finally:
            log.close()
        commands_csv = out_dir / "commands.csv"
        _write_commands(commands_csv, robot.commands)
        plot_png = out_dir / "plot.png"
        _write_plot(plot_png, robot, watch.rows, f"{path.name}  tree {loaded.name}  {stats.ticks} ticks at "
                                                 f"{rate_hz:g} Hz  mount: {mount_source}")
        counts: dict[str, int] = {}
        for entry in log.entries[1:]:
            counts[entry["kind"]] = counts.get(entry["kind"], 0) + 1
        return {"bag": str(path), "tree": loaded.name, "tree_file": str(loaded.source), "ticks": stats.ticks,
                "duration_s": round(clock.now() - bag.start_ns / 1e9, 6), "rate_hz": rate_hz,
                "tick_ms_p50": round(stats.tick_ms_p50, 3), "tick_ms_p95": round(stats.tick_ms_p95, 3),
                "decisions": str(out_dir / "decisions.jsonl"), "decision_count": len(log.entries) - 1,
                "decision_counts": counts, "commands": str(commands_csv), "command_count": len(robot.commands),
                "plot": str(plot_png), "mount": mount_source, "received": robot.received,
                "dropped": robot.dropped.counts, "dropped_first": robot.dropped.first,
                "gate_interventions": io.gate.intervention_count}
    finally:
        bag.close()


def _write_commands(path: Path, commands: list[tuple[float, Any]]) -> None:
    from bt_companion.errors import UserError

    try:
        with path.open("w", encoding="utf-8") as fh:
            fh.write("t,vx,vy,wz\n")
            for t, cmd in commands:
                fh.write(f"{t:.6f},{cmd.vx:.6f},{cmd.vy:.6f},{cmd.wz:.6f}\n")
    except OSError as exc:
        raise UserError(f"cannot write {path}: {exc.strerror or exc}") from None


_PALETTE = [(200, 90, 20), (0, 130, 240), (150, 150, 0), (170, 40, 130), (30, 90, 170), (90, 120, 0),
            (210, 60, 180), (60, 160, 230), (120, 70, 20), (20, 60, 120)]  # BGR, one per track ID
_ROBOT = (30, 30, 220)
_INK = (40, 40, 40)


def _write_plot(path: Path, robot: Any, rows: list[tuple[float, int, float, float, bool]], title: str) -> None:
    """plot.png: the top-down map (left) and vx, vy, wz over time (right), drawn with OpenCV."""
    import cv2
    import numpy as np

    from bt_companion.errors import UserError

    img = np.full((760, 1500, 3), 255, np.uint8)
    cv2.putText(img, title, (16, 26), cv2.FONT_HERSHEY_SIMPLEX, 0.55, _INK, 1, cv2.LINE_AA)
    _draw_map(img, (16, 44, 720, 700), robot.odometry, rows)
    t0 = robot.bag.start_ns / 1e9
    t1 = max(robot.bag.end_ns / 1e9, t0 + 1e-3)
    strips = (("vx (m/s)", 0, (-0.7, 1.7)), ("vy (m/s)", 1, (-1.1, 1.1)), ("wz (rad/s)", 2, (-1.6, 1.6)))
    for k, (label, axis, yr) in enumerate(strips):
        box = (800, 60 + k * 232, 680, 190)
        _draw_strip(img, box, label, (t0, t1), yr, robot.commands, robot.recorded_commands, axis, last=k == 2)
    if not cv2.imwrite(str(path), img):
        raise UserError(f"cannot write {path}")


def _draw_map(img: Any, box: tuple[int, int, int, int], odometry: list[Any],
              rows: list[tuple[float, int, float, float, bool]]) -> None:
    """The robot's path (red, from the odometry) and each track's (a colour per ID; bold while a member)."""
    import math

    import cv2
    import numpy as np

    x0, y0, w, h = box
    cv2.rectangle(img, (x0, y0), (x0 + w, y0 + h), (200, 200, 200), 1)
    xy = [(s.x, s.y) for s in odometry] + [(r[2], r[3]) for r in rows]
    if not xy:
        cv2.putText(img, "no odometry, no tracks", (x0 + 20, y0 + 40), cv2.FONT_HERSHEY_SIMPLEX, 0.6, _INK, 1)
        return
    pts = np.array(xy, dtype=float)
    lo, hi = pts.min(axis=0) - 1.5, pts.max(axis=0) + 1.5
    scale = min((w - 50) / max(hi[0] - lo[0], 1e-6), (h - 60) / max(hi[1] - lo[1], 1e-6))
    # the same scale on both axes, the data centred in the box (and the box's spare room on the map)
    spare = np.array([w - 50, h - 60]) / scale - (hi - lo)
    lo, hi = lo - spare / 2, hi + spare / 2

    def px(x: float, y: float) -> tuple[int, int]:  # x right, y up, as RViz draws odom from above
        return int(x0 + 40 + (x - lo[0]) * scale), int(y0 + h - 30 - (y - lo[1]) * scale)

    spacing = next(s for s in (1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 1e9) if (hi - lo).max() / s <= 12)
    for gx in np.arange(math.ceil(lo[0] / spacing) * spacing, hi[0], spacing):
        cv2.line(img, px(gx, lo[1]), px(gx, hi[1]), (235, 235, 235), 1)
        cv2.putText(img, f"{gx:g}", (px(gx, lo[1])[0] - 8, y0 + h - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.38, _INK, 1)
    for gy in np.arange(math.ceil(lo[1] / spacing) * spacing, hi[1], spacing):
        cv2.line(img, px(lo[0], gy), px(hi[0], gy), (235, 235, 235), 1)
        cv2.putText(img, f"{gy:g}", (x0 + 4, px(lo[0], gy)[1] + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.38, _INK, 1)
    by_id: dict[int, list[tuple[float, float, float, bool]]] = {}
    for t, tid, x, y, member in rows:
        by_id.setdefault(tid, []).append((t, x, y, member))
    for tid, track in sorted(by_id.items()):
        colour = _PALETTE[tid % len(_PALETTE)]
        for (ta, xa, ya, ma), (tb, xb, yb, _) in itertools.pairwise(track):
            if tb - ta <= 0.5:  # a gap (the track was not reported) is not drawn across
                cv2.line(img, px(xa, ya), px(xb, yb), colour, 4 if ma else 1, cv2.LINE_AA)
        _, xe, ye, _ = track[-1]
        cv2.putText(img, f"#{tid}", (px(xe, ye)[0] + 5, px(xe, ye)[1] - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1,
                    cv2.LINE_AA)
    if odometry:
        path_px = np.array([px(s.x, s.y) for s in odometry], dtype=np.int32)
        cv2.polylines(img, [path_px], False, _ROBOT, 2, cv2.LINE_AA)
        cv2.circle(img, tuple(int(v) for v in path_px[0]), 6, _ROBOT, 2, cv2.LINE_AA)
        end = odometry[-1]
        tip = px(end.x + 0.8 * math.cos(end.yaw), end.y + 0.8 * math.sin(end.yaw))
        cv2.arrowedLine(img, px(end.x, end.y), tip, _ROBOT, 2, cv2.LINE_AA, tipLength=0.35)
    cv2.putText(img, f"odom frame, grid {spacing:g} m   robot: red (o start, arrow end)   tracks: #ID, "
                     f"bold while in the group", (x0 + 8, y0 + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.42, _INK, 1,
                cv2.LINE_AA)


def _draw_strip(img: Any, box: tuple[int, int, int, int], label: str, tr: tuple[float, float],
                yr: tuple[float, float], commands: list[tuple[float, Any]], recorded: list[tuple[float, Any]],
                axis: int, last: bool) -> None:
    """One command component over time: replayed (blue steps) over the bag's own cmd_vel (wide, grey)."""
    import cv2
    import numpy as np

    x0, y0, w, h = box
    values = [(c.vx, c.vy, c.wz)[axis] for _, c in [*commands, *recorded]]
    lo, hi = min([yr[0], *values]), max([yr[1], *values])
    cv2.rectangle(img, (x0, y0), (x0 + w, y0 + h), (200, 200, 200), 1)

    def px(t: float, v: float) -> tuple[int, int]:
        return int(x0 + (t - tr[0]) / (tr[1] - tr[0]) * w), int(y0 + h - (v - lo) / (hi - lo) * h)

    cv2.line(img, px(tr[0], 0.0), px(tr[1], 0.0), (180, 180, 180), 1)
    for v in (lo, hi):
        cv2.putText(img, f"{v:.1f}", (x0 - 34, px(tr[0], v)[1] + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.38, _INK, 1)
    cv2.putText(img, label, (x0 + 6, y0 + 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, _INK, 1, cv2.LINE_AA)

    def steps(series: list[tuple[float, Any]]) -> np.ndarray:
        out: list[tuple[int, int]] = []
        for k, (t, c) in enumerate(series):
            v = (c.vx, c.vy, c.wz)[axis]
            t_next = series[k + 1][0] if k + 1 < len(series) else tr[1]
            out += [px(t, v), px(t_next, v)]
        return np.array(out, dtype=np.int32).reshape(-1, 2)

    if recorded:  # under the replayed line, wide, so that both show where they agree
        cv2.polylines(img, [steps(recorded)], False, (190, 190, 190), 5, cv2.LINE_AA)
    if commands:
        cv2.polylines(img, [steps(commands)], False, (200, 90, 20), 1, cv2.LINE_AA)
    if last:
        for t in np.linspace(tr[0], tr[1], 6):
            cv2.putText(img, f"{t - tr[0]:.0f}", (px(t, lo)[0] - 6, y0 + h + 16), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                        _INK, 1)
        cv2.putText(img, "s from the bag's start   blue: replayed commands   wide grey: the bag's own cmd_vel",
                    (x0, y0 + h + 36), cv2.FONT_HERSHEY_SIMPLEX, 0.42, _INK, 1, cv2.LINE_AA)
