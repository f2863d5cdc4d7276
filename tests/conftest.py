"""Shared fixtures: a clean py_trees blackboard per test, and small tree-writing helpers."""

from __future__ import annotations

import textwrap
from pathlib import Path

import py_trees
import pytest


@pytest.fixture(autouse=True)
def _clean_blackboard():
    """py_trees' blackboard is process-global; each test starts and ends with it empty."""
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


@pytest.fixture
def write_yaml(tmp_path: Path):
    """Write dedented YAML text to tmp_path/name and return the path."""

    def _write(name: str, text: str) -> Path:
        path = tmp_path / name
        path.write_text(textwrap.dedent(text).lstrip("\n"), encoding="utf-8")
        return path

    return _write
