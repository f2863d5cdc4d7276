"""``bt-companion reasoners [--json]``: every installed reasoner backend with its profile options."""

from __future__ import annotations

import argparse
import json
from typing import Any

from bt_companion.reasoning.backends import BackendRegistry


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("reasoners", help="list installed reasoner backends and their profile options")
    parser.add_argument("--json", action="store_true", help="print the backends as JSON")
    parser.set_defaults(func=run)


def describe_all(registry: BackendRegistry) -> list[dict[str, Any]]:
    """Each backend's declaration with where it comes from (importing each backend's module, no SDK)."""
    out = []
    for name in registry.names():
        provider = registry.providers[name]
        described = registry.get(name).describe()
        out.append({**described, "provider": provider.target, "package": provider.distribution})
    return out


def run(args: argparse.Namespace) -> int:
    described = describe_all(BackendRegistry.from_entry_points())
    if args.json:
        print(json.dumps(described, indent=2, default=str))
        return 0
    for backend in described:
        inline = ", inline" if backend["inline"] else ""
        print(f"{backend['name']}  ({backend['package']}: {backend['provider']}{inline})")
        if backend["summary"]:
            print(f"  {backend['summary']}")
        for name, option in backend["options"].items():
            default = "required" if option["required"] else f"default {option['default']!r}"
            print(f"  {name}: {option['type']} ({default})  {option['description']}")
        print()
    return 0
