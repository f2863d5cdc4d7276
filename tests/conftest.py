"""Shared fixtures: a clean py_trees blackboard per test, small tree-writing helpers, and
the Hypothesis profiles.

Hypothesis profiles (``HYPOTHESIS_PROFILE=name`` picks one; ``ci`` by default):

* ``ci`` -- what ``make test`` runs: derandomised (each property test draws the same
  examples on every run and machine, seeded from the test's own code), 200 examples
  unless a test asks for fewer, no deadline and no too-slow health check (shared, noisy
  machines). Hypothesis allows no example database with ``derandomize``: a run must not
  depend on what an earlier run found, so a failure it finds is pinned with ``@example``.
* ``dev`` -- hunting for bugs: randomised, 1000 examples, and the example database under
  ``.hypothesis/`` (git-ignored), so a failure found once is replayed first next time.
"""

from __future__ import annotations

import os
import textwrap
from pathlib import Path

import py_trees
import pytest
from hypothesis import HealthCheck, settings
from hypothesis.database import DirectoryBasedExampleDatabase

_ROOT = Path(__file__).resolve().parent.parent

settings.register_profile(
    "ci", derandomize=True, database=None, max_examples=200, deadline=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "dev", derandomize=False, database=DirectoryBasedExampleDatabase(str(_ROOT / ".hypothesis" / "examples")),
    max_examples=1000, deadline=None, print_blob=True, suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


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
