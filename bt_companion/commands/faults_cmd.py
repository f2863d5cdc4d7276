"""``bt-companion faults --list [--json]`` (docs/ARCHITECTURE.md, "Faults"): every fault kind with its options.

``--check FILE`` validates a ``bt_companion.faults/1`` file without running anything (the same
one-line ``FILE:LINE`` errors ``sim --faults`` and ``bench --faults`` give).
"""

from __future__ import annotations

import argparse
import json


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("faults", help="list the fault kinds of --faults files, or check a file")
    parser.add_argument("--list", action="store_true", help="print every fault kind with its options and defaults")
    parser.add_argument("--json", action="store_true", help="with --list: print the kinds as JSON")
    parser.add_argument("--check", metavar="FILE", help="validate a faults file and print its faults")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from bt_companion.sim.faults import FORMAT, describe_kinds, load_faults

    if args.check:
        plan = load_faults(args.check)
        for f in plan.faults:
            print(f"{f.where}: {f.kind} t_s={list(f.t_s)}")
        print(f"{args.check}: {len(plan.faults)} fault(s), ok")
        return 0
    kinds = describe_kinds()
    if args.json:
        print(json.dumps(kinds, indent=2, default=str))
        return 0
    print(f"Fault kinds of '{FORMAT}' files: faults: [{{kind: NAME, t_s: [start, end], ...options}}]")
    print("(t_s: sim seconds, start <= t < end; every option has a default)\n")
    for k in kinds:
        print(f"{k['kind']}  {k['summary']}")
        for name, opt in k["options"].items():
            extra = ""
            if "choices" in opt:
                extra = f", one of {opt['choices']}"
            else:
                bounds = [f"{key} {opt[key]:g}" for key in ("minimum", "maximum", "above") if key in opt]
                extra = f", {', '.join(bounds)}" if bounds else ""
            default = list(opt["default"]) if isinstance(opt["default"], tuple) else opt["default"]
            print(f"  {name}: {opt['type']} (default {default!r}{extra})  {opt['description']}")
        print()
    return 0
