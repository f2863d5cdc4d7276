"""The ``bt-companion`` command: subcommands discovered from ``bt_companion.commands``.

Each module there defines ``register(subparsers)`` and the function its subparser runs,
so a new command is a new file, not an edit here. Bad input (``UserError``) is printed
as one ``error:`` line with exit status 2; a traceback means a bug in this package.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys
from collections.abc import Sequence

import bt_companion
import bt_companion.commands
from bt_companion.errors import UserError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bt-companion",
        description="Group-companion robot: behaviour trees, simulator, evaluation tools.",
    )
    parser.add_argument("--version", action="version", version=f"bt-companion {bt_companion.__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(bt_companion.commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"bt_companion.commands.{info.name}")
        register = getattr(module, "register", None)
        if callable(register):
            register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    try:
        return int(func(args) or 0)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `bt-companion skills | head` closed our stdout: not an error
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
