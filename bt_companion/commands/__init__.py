"""Subcommands of ``bt-companion``: one module each, found by ``bt_companion.cli``."""

from __future__ import annotations

import os
from pathlib import Path

from bt_companion.errors import UserError


def available_cpus() -> int:
    """The CPUs this process may run on (its affinity, which a container or ``taskset`` narrows)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def output_dir(path: str | Path) -> Path:
    """Create (if needed) the folder a command writes into; a failure is a one-line UserError."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create output directory {out}: {exc.strerror or exc}") from None
    return out
