"""``bt-companion render``: the reasoner's two input pictures for any moment of any scenario.

    bt-companion render --scenario NAME|FILE --t 12.5 -o DIR [--seed 0] [--tree NAME|FILE]
                        [--group truth|geometric] [--size 768]

Simulates the scenario (oracle tracks: ground-truth IDs with tracker-like noise) up to time
``t`` and writes, into DIR:

- ``group_t<T>.png``: the group-identification picture, and ``group_t<T>.txt`` with the
  prompt a VLM would get beside it;
- ``space_t<T>.png``: the interaction-space picture of the group, and ``space_t<T>.txt``.

How the robot moves until ``t``: with ``--tree`` the given tree drives it (e.g. the companion
tree); without, a simple pacer keeps it walking beside the true companion group (on the
group's right, 1.2 m out), which is where a companion robot would be, so the pictures look
like the ones a running robot asks about. ``--group`` picks the group the space is built
around: the ground-truth companions (default) or the geometric reasoner's answer.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import cv2
import numpy as np

from bt_companion.commands import output_dir
from bt_companion.errors import UserError
from bt_companion.model import Group, Scene, VelocityCommand, wrap_angle

PACE_GAP_M = 1.2
PACE_STEP_S = 0.1
TRAIL_S = 4.0  # seconds of path drawn, as VlmReasoner's default


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("render", help="write the VLM's input pictures for a scenario at time t")
    parser.add_argument("--scenario", required=True, metavar="NAME|FILE", help="scenario name or YAML file")
    parser.add_argument("--t", required=True, type=float, metavar="SECONDS", help="sim time of the pictures")
    parser.add_argument("-o", "--out", required=True, metavar="DIR", help="directory to write the pictures to")
    parser.add_argument("--seed", type=int, default=0, help="scenario seed (default 0)")
    parser.add_argument("--tree", default=None, metavar="NAME|FILE",
                        help="drive the robot with this tree until t (default: a simple pacer)")
    parser.add_argument("--group", choices=("truth", "geometric"), default="truth",
                        help="group the interaction space is built around (default truth)")
    parser.add_argument("--size", type=int, default=768, help="group picture size in pixels (default 768)")
    parser.set_defaults(func=run)


def _pace(sim, io) -> None:
    """Command the robot toward a slot beside the true companions (their right side)."""
    members = sim.companions()
    tracks = [tr for tr in sim.oracle_tracks() if tr.id in members]
    robot = sim.robot_state()
    if not tracks:
        io.command(VelocityCommand.zero())
        return
    pts = np.array([tr.position for tr in tracks])
    vel = np.mean([tr.velocity for tr in tracks], axis=0)
    speed = float(np.hypot(*vel))
    heading = math.atan2(vel[1], vel[0]) if speed > 0.2 else robot.yaw
    right = np.array([math.sin(heading), -math.cos(heading)])
    centre = pts.mean(axis=0)
    lateral = float(np.max((pts - centre) @ right)) + PACE_GAP_M
    target = centre + right * lateral
    v = vel + 1.2 * (target - robot.position)
    norm = float(np.hypot(*v))
    if norm > 1.5:
        v = v * (1.5 / norm)
    c, s = math.cos(robot.yaw), math.sin(robot.yaw)
    yaw_err = wrap_angle(heading - robot.yaw)
    wz = float(np.clip(2.0 * yaw_err, -2.0, 2.0))
    io.command(VelocityCommand(vx=c * v[0] + s * v[1], vy=-s * v[0] + c * v[1], wz=wz))


def run(args: argparse.Namespace) -> int:
    from bt_companion.reasoning import render
    from bt_companion.reasoning.geometric import GeometricReasoner
    from bt_companion.reasoning.prompts import cell_values, format_ids, group_values, load_prompt
    from bt_companion.sim.scenario import load_scenario
    from bt_companion.sim.sim_io import SimClock, SimIO
    from bt_companion.sim.simulation import SimConfig, Simulation
    from bt_companion.space import build_space

    scenario = load_scenario(args.scenario)
    if not (math.isfinite(args.t) and 0.0 <= args.t <= scenario.duration_s):
        raise UserError(f"--t must be within the scenario's 0..{scenario.duration_s:g} s, got {args.t}")
    if not 128 <= args.size <= 4096:
        raise UserError(f"--size must be in 128..4096 pixels, got {args.size}")
    out = output_dir(args.out)

    with Simulation(scenario, args.seed, SimConfig(perception="oracle")) as sim:
        trail: list[tuple[float, float, float]] = []
        sim.listeners.append(lambda s: trail.append((s.t, s.robot.state(s.t).x, s.robot.state(s.t).y)))
        io = SimIO(sim)
        if args.tree:
            _drive_with_tree(sim, io, SimClock(sim), args.tree, args.t)
        else:
            t = 0.0
            while t < args.t - 1e-9:
                _pace(sim, io)
                t = min(args.t, t + PACE_STEP_S)
                sim.advance_to(t)
        scene = Scene(t=sim.t, robot=sim.robot_state(), tracks=sim.oracle_tracks(),
                      obstacles=np.asarray(sim.oracle_obstacles()))
        truth = sim.companions() & scene.track_ids
    stem = f"t{args.t:g}"
    robot_trail = np.array(trail, dtype=float).reshape(-1, 3)
    group_png = out / f"group_{stem}.png"
    _write(group_png, render.render_group_image(scene, robot_trail=robot_trail, size_px=args.size, trail_s=TRAIL_S))
    ids = sorted(scene.track_ids)
    texts = load_prompt("identify_group").render(**group_values(scene, None, trail_s=TRAIL_S))
    _write_text(out / f"group_{stem}.txt", texts)
    print(f"wrote {group_png} ({len(ids)} people; true companions {format_ids(truth)})")

    if args.group == "truth":
        members = truth
    else:
        answer = GeometricReasoner().identify_group(scene, None)
        members = answer.group.members if answer.ok and answer.group is not None else frozenset()
    if not members:
        raise UserError(f"no companion member is visible at t={args.t:g} s: the interaction-space picture "
                        f"needs a group (wrote only {group_png})")
    group = Group(frozenset(members), scene.t)
    space = build_space(scene, group)
    space_png = out / f"space_{stem}.png"
    _write(space_png, render.render_space_image(scene, group, space, robot_trail=robot_trail, trail_s=TRAIL_S))
    texts = load_prompt("select_cell").render(**cell_values(scene, group, space, None, trail_s=TRAIL_S))
    _write_text(out / f"space_{stem}.txt", texts)
    unsafe = int(space.unsafe.sum())
    print(f"wrote {space_png} ({space.n_cols} columns x {space.n_rows} rows, {unsafe} unsafe; "
          f"group {format_ids(members)} from {args.group})")
    return 0


def _drive_with_tree(sim, io, clock, tree: str, t_end: float) -> None:
    import py_trees

    from bt_companion.tree.context import Context
    from bt_companion.tree.loader import load_tree
    from bt_companion.tree.runtime import Runtime

    py_trees.blackboard.Blackboard.clear()
    runtime = Runtime(tree=load_tree(tree), context=Context(io=io, clock=clock, config={}), rate_hz=10.0)
    runtime.run(duration_s=t_end)
    sim.advance_to(t_end)


def _write(path: Path, image: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image):
        raise UserError(f"cannot write {path}")


def _write_text(path: Path, texts) -> None:
    try:
        path.write_text(f"# prompt {texts.version}\n\n## system\n{texts.system}\n\n## user\n{texts.user}\n",
                        encoding="utf-8")
    except OSError as exc:
        raise UserError(f"cannot write {path}: {exc.strerror or exc}") from None
