"""User-facing errors: bad input that the CLI reports in one line, never as a traceback."""

from __future__ import annotations


class UserError(Exception):
    """Bad input from a user (a file, a flag, a config value); the message says what and where.

    The CLI catches it, prints ``error: <message>`` on one line and exits with status 2.
    """


class ConfigError(UserError):
    """A run configuration value (reasoner profile, parameter) is missing or invalid."""
