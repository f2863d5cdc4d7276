"""BuildInteractionSpace and FixedCell in a loaded tree, on a manual clock."""

from __future__ import annotations

import math

import numpy as np
import py_trees
import pytest
from py_trees.common import Status
from reasoning_helpers import walking_track

from bt_companion.model import Group, RobotState
from bt_companion.tree.clock import ManualClock
from bt_companion.tree.context import Context
from bt_companion.tree.loader import load_tree
from bt_companion.tree.runtime import Runtime

TREE = """
format: bt_companion/1
main: T
trees:
  T:
    root:
      type: Sequence
      memory: false
      children:
        - type: BuildInteractionSpace
          params: {{frame: {frame}, heading_tau_s: {tau}}}
          in: {{group: "{{group}}", tracks: "{{tracks}}", robot: "{{robot}}", obstacles: "{{obstacles}}"}}
          out: {{space: "{{space}}"}}
        - type: FixedCell
          params: {{row: {row}, col: {col}{extra}}}
          in: {{space: "{{space}}"}}
          out: {{goal: "{{goal}}", cell: "{{cell}}", source: "{{source}}"}}
"""


def runtime(tmp_path, clock, frame="heading", tau=0.0, row=1, col=-1, extra="") -> Runtime:
    path = tmp_path / "t.yaml"
    path.write_text(TREE.format(frame=frame, tau=tau, row=row, col=col, extra=extra))
    rt = Runtime(tree=load_tree(path), context=Context(io=None, clock=clock, config={}))
    rt.setup()
    return rt


def publish(t: float, vy: float = 0.0, members=frozenset({1, 2})) -> None:
    bb = py_trees.blackboard.Blackboard
    tracks = (walking_track(1, 1.1 * t, 0.0, 1.1, vy, t), walking_track(2, 1.1 * t, 0.8, 1.1, vy, t),
              walking_track(9, 20.0, 9.0, -1.0, 0.0, t))
    bb.set("/tracks", tracks)
    bb.set("/robot", RobotState(t=t, x=1.1 * t, y=-1.2, yaw=0.0, vx=1.1))
    bb.set("/obstacles", np.zeros((0, 2)))
    bb.set("/group", Group(members, t))


def get(key):
    return py_trees.blackboard.Blackboard.storage.get(key)


def test_space_and_fixed_cell_goal(tmp_path):
    clock = ManualClock(5.0)
    rt = runtime(tmp_path, clock, row=1, col=-1)
    try:
        publish(clock.now())
        assert rt.tick_once() == Status.SUCCESS
        space = get("/space")
        assert space.frame == "heading" and space.yaw == pytest.approx(0.0, abs=1e-6)
        cell = get("/cell")
        assert (cell.row, cell.col) == (1, space.n_cols)  # col -1 = the last column
        goal = get("/goal")
        assert (goal.x, goal.y) == pytest.approx((cell.x, cell.y))
        assert goal.source == "fixed" and get("/source") == "fixed"
        assert goal.yaw == pytest.approx(0.0, abs=1e-6)
    finally:
        rt.shutdown()


def test_fixed_cell_clamps_to_a_small_grid_and_require_safe_fails(tmp_path):
    clock = ManualClock(5.0)
    rt = runtime(tmp_path, clock, row=50, col=2)
    try:
        publish(clock.now())
        assert rt.tick_once() == Status.SUCCESS
        assert get("/cell").row == get("/space").n_rows
    finally:
        rt.shutdown()
    py_trees.blackboard.Blackboard.clear()
    # The cell at the middle row and column sits on the members: unsafe.
    rt = runtime(tmp_path, clock, row=5, col=4, extra=", require_safe: true")
    try:
        publish(clock.now())
        assert rt.tick_once() == Status.FAILURE
    finally:
        rt.shutdown()


def test_fixed_cell_rejects_row_zero(tmp_path):
    path = tmp_path / "t.yaml"
    path.write_text(TREE.format(frame="heading", tau=0.0, row=0, col=1, extra=""))
    with pytest.raises(Exception, match="1-based"):
        load_tree(path)


def test_heading_filter_and_global_frame(tmp_path):
    clock = ManualClock(5.0)
    rt = runtime(tmp_path, clock, tau=1.0)
    try:
        publish(clock.now())
        rt.tick_once()
        assert get("/space").yaw == pytest.approx(0.0, abs=1e-6)
        clock.advance(0.1)
        publish(clock.now(), vy=1.1)  # the group turns 45 degrees at once
        rt.tick_once()
        yaw = get("/space").yaw
        assert 0.0 < yaw < math.radians(10)  # filtered: 1 - exp(-0.1) of the way
    finally:
        rt.shutdown()
    py_trees.blackboard.Blackboard.clear()
    rt = runtime(tmp_path, clock, frame="global")
    try:
        publish(clock.now(), vy=1.1)
        rt.tick_once()
        assert get("/space").frame == "global" and get("/space").yaw == 0.0
    finally:
        rt.shutdown()


def test_build_fails_without_visible_members(tmp_path):
    clock = ManualClock(5.0)
    rt = runtime(tmp_path, clock)
    try:
        publish(clock.now(), members=frozenset({42}))
        assert rt.tick_once() == Status.FAILURE
        assert get("/space") is None
    finally:
        rt.shutdown()
