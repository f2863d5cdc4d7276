"""Cells in front of a narrow passage: the slot that will still be there, and carrying it over.

A walking group nearing a passage loses the cells beside it to the walls a few seconds later;
the geometric reasoner (and so the simulated VLM, which answers with its choice) falls in
behind before that (``CellParams.path_lookahead_s``), and an answer naming a cell behind the
group keeps its distance from the last member when the group's extent changes
(``questions.place_in_group_frame``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from reasoning_helpers import walking_track

from bt_companion.model import Group, RobotState, Scene
from bt_companion.reasoning.geometric import CellParams, GeometricReasoner, cell_costs, path_runs_into_obstacle
from bt_companion.reasoning.questions import live_slot, place_in_group_frame
from bt_companion.space import build_space

T = 10.0
G = Group(frozenset({1, 2, 3}), T)


def passage(x0: float, x1: float, half_width: float = 0.9, depth: float = 3.0) -> np.ndarray:
    """Two blocks from x0 to x1 leaving y in +-half_width free, as a LiDAR sees them: the faces
    towards the group (x = x0, out to +-depth) and the passage's walls (points every 5 cm)."""
    xs = np.arange(x0, x1, 0.05)
    ys = np.arange(half_width, depth, 0.05)
    return np.concatenate([np.column_stack([xs, np.full_like(xs, half_width)]),
                           np.column_stack([xs, np.full_like(xs, -half_width)]),
                           np.column_stack([np.full_like(ys, x0), ys]),
                           np.column_stack([np.full_like(ys, x0), -ys])])


def walking_group(obstacles: np.ndarray, xs=(10.0, 10.0, 10.0), ys=(0.0, 0.8, -0.8), vx: float = 1.1) -> Scene:
    members = tuple(walking_track(i + 1, x, y, vx, 0.0) for i, (x, y) in enumerate(zip(xs, ys, strict=True)))
    return Scene(t=T, robot=RobotState(t=T, x=9.5, y=-1.8, yaw=0.0, vx=vx), tracks=members, obstacles=obstacles)


def test_a_cell_whose_path_runs_into_a_wall_is_flagged_by_the_horizon():
    walls = passage(12.0, 17.0)
    sc = walking_group(walls)
    space = build_space(sc, G)
    beside = space.index_of((10.0, -1.9))  # abreast on the right, 1.1 m past member 3
    behind = space.index_of((8.5, 0.0))  # 1.5 m behind the group, on its centre line
    assert beside is not None and behind is not None and space.is_safe(*beside) and space.is_safe(*behind)
    soon = path_runs_into_obstacle(space, walls, 3.0)
    assert soon[beside[0] - 1, beside[1] - 1]  # reaches the blocks (x = 12) in ~1.8 s
    assert not soon[behind[0] - 1, behind[1] - 1]  # the centre line stays 0.9 m from both walls
    assert not path_runs_into_obstacle(space, walls, 1.0)[beside[0] - 1, beside[1] - 1]  # not that soon
    standing = dataclasses.replace(space, velocity=(0.0, 0.0))
    assert not path_runs_into_obstacle(standing, walls, 5.0)[beside[0] - 1, beside[1] - 1]
    assert not path_runs_into_obstacle(space, np.zeros((0, 2)), 5.0).any()


def test_falls_in_behind_before_a_narrow_passage():
    sc = walking_group(passage(12.0, 17.0))
    space = build_space(sc, G)
    off = GeometricReasoner(path_lookahead_s=0.0).select_cell(sc, G, space, None)
    on = GeometricReasoner(path_lookahead_s=3.0).select_cell(sc, G, space, None)
    assert off.ok and on.ok
    u_off, v_off = space.to_local(off.cell.position)
    assert abs(v_off) > 0.8 + 0.9 and abs(u_off) <= 0.5  # without it: beside, abreast, as in the open
    u_on, v_on = space.to_local(on.cell.position)
    assert u_on <= -1.0 + 1e-9 and abs(v_on) <= 0.3  # with it: behind the group, in its lane
    assert "running into an obstacle within" in on.reasoning and " 0 running into" not in on.reasoning
    # in the open nothing changes: the same cell as without the rule
    open_sc = walking_group(np.zeros((0, 2)))
    open_space = build_space(open_sc, G)
    a = GeometricReasoner(path_lookahead_s=3.0).select_cell(open_sc, G, open_space, None)
    b = GeometricReasoner(path_lookahead_s=0.0).select_cell(open_sc, G, open_space, None)
    assert (a.cell.row, a.cell.col) == (b.cell.row, b.cell.col)


def test_the_rule_never_excludes_the_last_admissible_cells():
    across = np.column_stack([np.full(200, 13.0), np.linspace(-5.0, 5.0, 200)])  # a wall across the way
    sc = walking_group(across)
    space = build_space(sc, G)
    costs_off, _ = cell_costs(sc, G, space, None, CellParams(path_lookahead_s=0.0))
    costs_on, why = cell_costs(sc, G, space, None, CellParams(path_lookahead_s=6.0))
    assert np.isfinite(costs_off).any()
    # every cell reaches the wall within 6 s: excluding them all would leave no cell at all
    assert path_runs_into_obstacle(space, across, 6.0)[np.isfinite(costs_off)].all()
    np.testing.assert_array_equal(np.isfinite(costs_on), np.isfinite(costs_off))
    assert "0 running into an obstacle" in why


def test_a_cell_behind_a_single_file_keeps_its_distance_from_the_last_member():
    # asked while the group walked in single file (3 m long), answered: behind it, in its lane
    strung = walking_group(np.zeros((0, 2)), xs=(8.5, 10.0, 11.5), ys=(0.0, 0.0, 0.0))
    asked = build_space(strung, G)
    answered = asked.cell(asked.index_of((7.0, 0.0))[0], 1)
    assert asked.to_local(answered.position)[0] < asked.x_min  # behind the last member
    # now the group has closed up to 1 m long and spread out to 1.6 m wide
    closed = walking_group(np.zeros((0, 2)), xs=(9.5, 10.0, 10.5), ys=(0.0, 0.8, -0.8))
    live = build_space(closed, G)
    assert (live.n_rows, live.n_cols) != (asked.n_rows, asked.n_cols)
    slot = live_slot(answered, asked, live)
    assert slot is not None
    gap_then = asked.x_min - asked.to_local(answered.position)[0]
    here = live.to_local(live.cell(*slot).position)
    assert abs((live.x_min - here[0]) - gap_then) <= live.params.delta_m / 2 + 1e-9  # as far behind
    assert abs(here[1]) <= live.params.delta_m / 2 + 1e-9  # still in the group's lane
    # measured from the group's centre, the same place would be 3 m behind it: off the live grid
    centre_relative = asked.to_local(answered.position)
    assert live.index_of(live.to_odom(centre_relative)) is None


def test_a_cell_beside_keeps_its_gap_and_a_level_cell_its_share_of_the_extent():
    wide = walking_group(np.zeros((0, 2)))  # members at y = -0.8, 0, 0.8
    asked = build_space(wide, G)
    narrow = walking_group(np.zeros((0, 2)), ys=(0.0, 0.3, -0.3))
    live = build_space(narrow, G)
    right = np.array([0.0, asked.y_min - 1.0])  # 1 m right of the rightmost member
    moved = place_in_group_frame(right, asked, live)
    assert moved[1] == pytest.approx(live.y_min - 1.0)
    middle = np.array([0.0, (asked.y_min + asked.y_max) / 2])
    assert abs(place_in_group_frame(middle, asked, live)[1] - (live.y_min + live.y_max) / 2) < 1e-9
    assert np.allclose(place_in_group_frame(right, asked, asked), right)
