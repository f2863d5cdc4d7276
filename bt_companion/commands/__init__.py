"""Subcommands of ``bt-companion``: one module each, found by ``bt_companion.cli``."""
