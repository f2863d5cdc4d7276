"""The core (model, space, perception, reasoning, control) imports neither py_trees nor ROS."""

from __future__ import annotations

import pkgutil
import subprocess
import sys

import pytest

import bt_companion

pytestmark = pytest.mark.slow

# every module of the core packages, found (not listed), so a new one is checked too
_CORE_TOP = ["bt_companion.model", "bt_companion.io", "bt_companion.clock", "bt_companion.space",
             "bt_companion.settings", "bt_companion.plugins", "bt_companion.errors"]
_CORE_PACKAGES = ("perception", "reasoning", "control")
CORE = _CORE_TOP + [
    m.name for m in pkgutil.walk_packages(bt_companion.__path__, "bt_companion.")
    if m.name.split(".")[1] in _CORE_PACKAGES
]


def test_the_core_list_is_found_not_written() -> None:
    assert "bt_companion.control.costs.barrier" in CORE and "bt_companion.reasoning.asking" in CORE


def test_core_modules_do_not_import_py_trees_or_rclpy():
    code = ("import sys\n" + "".join(f"import {m}\n" for m in CORE) +
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('py_trees', 'rclpy'))\nprint(bad)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
