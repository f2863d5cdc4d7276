"""The core (model, space, perception, reasoning, control) imports neither py_trees nor ROS."""

from __future__ import annotations

import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow

CORE = ["bt_companion.model", "bt_companion.io", "bt_companion.clock", "bt_companion.space",
        "bt_companion.perception", "bt_companion.perception.detect", "bt_companion.perception.track",
        "bt_companion.reasoning.geometric", "bt_companion.reasoning.worker", "bt_companion.reasoning.service",
        "bt_companion.reasoning.vlm", "bt_companion.reasoning.render", "bt_companion.control.mppi",
        "bt_companion.control.costmap"]


def test_core_modules_do_not_import_py_trees_or_rclpy():
    code = ("import sys\n" + "".join(f"import {m}\n" for m in CORE) +
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('py_trees', 'rclpy'))\nprint(bad)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
