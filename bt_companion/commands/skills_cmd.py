"""``bt-companion skills [--json|--schema]``: every registered skill with its ports and parameters."""

from __future__ import annotations

import argparse
import json

from bt_companion.tree.registry import SkillRegistry, describe_skill
from bt_companion.tree.schema import tree_schema


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("skills", help="list registered skills with ports and parameters")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--json", action="store_true", help="print the skills as JSON")
    group.add_argument("--schema", action="store_true", help="print a JSON schema of the tree format for editors")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    registry = SkillRegistry.from_entry_points()
    if args.schema:
        print(json.dumps(tree_schema(registry), indent=2, default=str))
        return 0
    described = [describe_skill(i, registry.get(i), registry.providers[i]) for i in registry.ids()]
    if args.json:
        print(json.dumps(described, indent=2, default=str))
        return 0
    for skill in described:
        print(f"{skill['id']}  ({skill['package']}: {skill['provider']})")
        if skill["summary"]:
            print(f"  {skill['summary']}")
        for title, key in (("in", "inputs"), ("out", "outputs")):
            for name, port in skill[key].items():
                req = "" if port["required"] else " (optional)"
                print(f"  {title:>3} {name}: {port['type']}{req}  {port['description']}")
        for name, param in skill["parameters"].items():
            default = "required" if param["required"] else f"default {param['default']!r}"
            print(f"  param {name}: {param['type']} ({default})  {param['description']}")
        print()
    return 0
