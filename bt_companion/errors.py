"""User-facing errors: bad input that the CLI reports in one line, never as a traceback."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class UserError(Exception):
    """Bad input from a user (a file, a flag, a config value); the message says what and where.

    The CLI catches it, prints ``error: <message>`` on one line and exits with status 2.
    """


class ConfigError(UserError):
    """A run configuration value (reasoner profile, parameter) is missing or invalid."""


def did_you_mean(word: str, candidates: Iterable[str]) -> str:
    """A ``" (did you mean 'x'?)"`` suffix for the closest candidate, or ``""``."""
    close = difflib.get_close_matches(word, sorted(candidates), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""
