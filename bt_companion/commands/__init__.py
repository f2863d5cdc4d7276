"""Subcommands of ``bt-companion``: one module each, found by ``bt_companion.cli``."""

from __future__ import annotations

from pathlib import Path

from bt_companion.errors import UserError


def output_dir(path: str | Path) -> Path:
    """Create (if needed) the folder a command writes into; a failure is a one-line UserError."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create output directory {out}: {exc.strerror or exc}") from None
    return out
