"""``bt-companion sim``: run one simulated episode of a tree on a scenario and print its metrics.

``bt-companion sim --scenario NAME|FILE --tree FILE --seed N [--perception lidar|oracle]
[--json] [--record DIR] [--faults FILE] [--watch]`` (issue 3, docs/ARCHITECTURE.md "Metrics").
With ``--json`` the output is one JSON object with the contract's keys; without it the same
values, one per line. ``--faults`` injects the faults of a ``bt_companion.faults/1`` file
(``bt-companion faults --list``). ``--watch`` redraws the tree's status (``tree/watch.py``) on
stderr once a second of sim time.

``--bag DIR`` also records the episode as a rosbag2 (``sim/bag_recorder.py``: points, odom,
cmd_vel, /tf, /tf_static, /diagnostics, /markers), which ``bt-companion replay DIR`` runs a tree on offline.

``--ros`` runs the simulator alone, as a separate process on the ROS graph
(``sim/ros_bridge.py``): it publishes ``/clock``, the LiDAR (``points``) and ``odom``, obeys
``cmd_vel``, and the tree runs in whatever node drives it (the installed ``companion`` with
``use_sim_time:=true``). ``--rate`` is its real-time factor. The metrics are the same, at the end.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from bt_companion.config import load_run_config
from bt_companion.errors import UserError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("sim", help="run a tree on a scenario in the pybullet simulator")
    parser.add_argument("--scenario", required=True, metavar="NAME|FILE",
                        help="a scenario name from sim/scenarios/ (e.g. s3_member_leaves) or a YAML file")
    parser.add_argument("--tree", metavar="FILE",
                        help="tree YAML file, or an installed tree's name (required, except with --ros)")
    parser.add_argument("--seed", type=int, default=0, metavar="N", help="random seed (default 0)")
    parser.add_argument("--perception", choices=("lidar", "oracle"), default=None,
                        help="simulated LiDAR + detector, or noisy ground-truth tracks (default oracle; "
                             "lidar with --bag or --ros, which record or publish the LiDAR)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--record", metavar="DIR", help="write trajectories.csv, plot.png and video.mp4 there")
    parser.add_argument("--lidar-points", type=int, default=20000, metavar="N",
                        help="rays per LiDAR scan (default 20000)")
    parser.add_argument("--rate-hz", type=float, default=10.0, help="tree tick rate in sim time (default 10)")
    parser.add_argument("--duration-s", type=float, default=None, metavar="S",
                        help="stop after this much sim time (default: the scenario's duration_s)")
    parser.add_argument("--config", metavar="FILE", help="run configuration YAML (e.g. reasoner profiles)")
    parser.add_argument("--decisions", metavar="FILE",
                        help="write the decision log here (default: DIR/decisions.jsonl with --record)")
    parser.add_argument("--faults", metavar="FILE",
                        help="inject the faults of a bt_companion.faults/1 file (bt-companion faults --list)")
    parser.add_argument("--watch", action="store_true",
                        help="redraw the tree's status (nodes, statuses, blackboard) on stderr once a second "
                             "of sim time")
    parser.add_argument("--bag", metavar="DIR",
                        help="also record the episode as a rosbag2 (MCAP) in DIR, a new directory "
                             "(bt-companion replay DIR runs a tree on it)")
    ros = parser.add_argument_group("the simulator on the ROS graph (--ros)")
    ros.add_argument("--ros", action="store_true",
                     help="publish /clock, points and odom and obey cmd_vel, for a ROS node to drive the robot "
                          "(the installed companion with use_sim_time:=true); no tree runs here")
    ros.add_argument("--rate", type=float, default=1.0, metavar="R",
                     help="with --ros: sim seconds per wall second, as ros2 bag play --rate (default 1.0, "
                          "real time); lower it on a slow or loaded computer")
    ros.add_argument("--wait-s", type=float, default=120.0, metavar="S",
                     help="with --ros: how long to wait (wall clock) for a node to subscribe (default 120)")
    parser.set_defaults(func=run)


def _check(args: argparse.Namespace) -> str:
    """Flags that make no sense together, or out of range: one-line UserErrors. The perception mode."""
    if not 1 <= args.lidar_points <= 2_000_000:
        raise UserError(f"--lidar-points must be in 1..2000000, got {args.lidar_points}")
    if not 0.5 <= args.rate_hz <= 100:
        raise UserError(f"--rate-hz must be in 0.5..100, got {args.rate_hz}")
    if args.duration_s is not None and not (math.isfinite(args.duration_s) and args.duration_s > 0):
        raise UserError(f"--duration-s must be a positive number of seconds, got {args.duration_s}")
    if args.ros:
        if args.tree:
            raise UserError("--ros: the tree runs in the ROS node that drives the robot (companion --ros-args "
                            "-p tree:=...), not here: leave out --tree")
        for flag, value in (("--faults", args.faults), ("--decisions", args.decisions), ("--config", args.config),
                            ("--watch", args.watch)):
            if value:
                raise UserError(f"--ros: {flag} belongs to the node that runs the tree, not to the simulator")
        if not (math.isfinite(args.rate) and 0.01 <= args.rate <= 100):
            raise UserError(f"--rate must be in 0.01..100 (sim seconds per wall second), got {args.rate}")
        if not (math.isfinite(args.wait_s) and args.wait_s > 0):
            raise UserError(f"--wait-s must be a positive number of seconds, got {args.wait_s}")
    elif not args.tree:
        raise UserError("--tree is required (a tree file or an installed tree's name), except with --ros")
    perception = args.perception or ("lidar" if args.bag or args.ros else "oracle")
    if perception != "lidar" and (args.bag or args.ros):
        raise UserError(f"{'--bag records' if args.bag else '--ros publishes'} the LiDAR: "
                        "--perception oracle has none (leave it out, or say --perception lidar)")
    return perception


def run(args: argparse.Namespace) -> int:
    from bt_companion.commands import available_cpus
    from bt_companion.sim.faults import load_faults
    from bt_companion.sim.lidar import LidarConfig

    perception = _check(args)
    if args.bag:
        from bt_companion.sim.bag_recorder import check_new

        check_new(Path(args.bag))  # before the simulator loads: the bag goes into a new directory
    # the episode has the machine: with the bullet caster, rays go out on up to 2 threads (LidarConfig.threads)
    lidar = LidarConfig(points=args.lidar_points, threads=min(2, available_cpus()))
    if args.ros:
        from bt_companion.sim.ros_bridge import run_bridge

        result = run_bridge(args.scenario, args.seed, lidar=lidar, duration_s=args.duration_s, rate=args.rate,
                            wait_s=args.wait_s, record_dir=args.record, bag=args.bag)
    else:
        from bt_companion.sim.runner import run_episode

        faults = load_faults(args.faults) if args.faults else None  # checked before anything runs
        observers: list[Any] = []
        if args.watch:
            from bt_companion.sim.runner import PostTickObserver
            from bt_companion.tree.watch import TerminalWatch

            observers.append(PostTickObserver(TerminalWatch(sys.stderr, period_s=1.0)))
        if args.bag:
            from bt_companion.sim.bag_recorder import EpisodeBag

            observers.append(EpisodeBag(args.bag))  # refuses an existing DIR before the episode runs
        result = run_episode(args.scenario, args.tree, args.seed, perception, rate_hz=args.rate_hz,
                             lidar=lidar, config=load_run_config(args.config), duration_s=args.duration_s,
                             record_dir=args.record, faults=faults, decisions=args.decisions, observers=observers)
    if args.json:
        print(json.dumps(result))
    else:
        width = max(len(k) for k in result)
        for key, value in result.items():
            print(f"{key:<{width}}  {json.dumps(value)}")
    return 0
