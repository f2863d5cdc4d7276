"""``bt-companion sim``: run one simulated episode of a tree on a scenario and print its metrics.

``bt-companion sim --scenario NAME|FILE --tree FILE --seed N [--perception lidar|oracle]
[--json] [--record DIR] [--faults FILE]`` (issue 3, docs/ARCHITECTURE.md "Metrics"). With ``--json`` the output
is one JSON object with the contract's keys; without it the same values, one per line. ``--faults``
injects the faults of a ``bt_companion.faults/1`` file (``bt-companion faults --list``).
"""

from __future__ import annotations

import argparse
import json

from bt_companion.config import load_run_config
from bt_companion.errors import UserError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("sim", help="run a tree on a scenario in the pybullet simulator")
    parser.add_argument("--scenario", required=True, metavar="NAME|FILE",
                        help="a scenario name from sim/scenarios/ (e.g. s3_member_leaves) or a YAML file")
    parser.add_argument("--tree", required=True, metavar="FILE", help="tree YAML file, or an installed tree's name")
    parser.add_argument("--seed", type=int, default=0, metavar="N", help="random seed (default 0)")
    parser.add_argument("--perception", choices=("lidar", "oracle"), default="oracle",
                        help="simulated LiDAR + detector, or noisy ground-truth tracks (default oracle)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--record", metavar="DIR", help="write trajectories.csv, plot.png and video.mp4 there")
    parser.add_argument("--lidar-points", type=int, default=20000, metavar="N",
                        help="rays per LiDAR scan (default 20000)")
    parser.add_argument("--rate-hz", type=float, default=10.0, help="tree tick rate in sim time (default 10)")
    parser.add_argument("--config", metavar="FILE", help="run configuration YAML (e.g. reasoner profiles)")
    parser.add_argument("--decisions", metavar="FILE",
                        help="write the decision log here (default: DIR/decisions.jsonl with --record)")
    parser.add_argument("--faults", metavar="FILE",
                        help="inject the faults of a bt_companion.faults/1 file (bt-companion faults --list)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from bt_companion.commands import available_cpus
    from bt_companion.sim.faults import load_faults
    from bt_companion.sim.lidar import LidarConfig
    from bt_companion.sim.runner import run_episode

    if not 1 <= args.lidar_points <= 2_000_000:
        raise UserError(f"--lidar-points must be in 1..2000000, got {args.lidar_points}")
    if not 0.5 <= args.rate_hz <= 100:
        raise UserError(f"--rate-hz must be in 0.5..100, got {args.rate_hz}")
    faults = load_faults(args.faults) if args.faults else None  # checked before anything runs
    # the episode has the machine: Bullet casts on up to 2 threads (sim/lidar.py LidarConfig.threads)
    lidar = LidarConfig(points=args.lidar_points, threads=min(2, available_cpus()))
    result = run_episode(args.scenario, args.tree, args.seed, args.perception, rate_hz=args.rate_hz,
                         lidar=lidar, config=load_run_config(args.config),
                         record_dir=args.record, faults=faults, decisions=args.decisions)
    if args.json:
        print(json.dumps(result))
    else:
        width = max(len(k) for k in result)
        for key, value in result.items():
            print(f"{key:<{width}}  {json.dumps(value)}")
    return 0
