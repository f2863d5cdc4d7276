"""Interaction space (paper eq. 2-5): hand-computed grids, frames, per-cell data, cell <-> metres."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bt_companion.model import Group, RobotState, Scene, Track
from bt_companion.space import SpaceParams, build_space, grid_size


def person(i: int, x: float, y: float, vx: float = 0.0, vy: float = 0.0) -> Track:
    return Track(id=i, t=0.0, x=x, y=y, vx=vx, vy=vy)


def scene(*tracks: Track, obstacles=None) -> Scene:
    obs = np.zeros((0, 2)) if obstacles is None else np.asarray(obstacles, dtype=float)
    return Scene(t=0.0, robot=RobotState(t=0.0, x=-5.0, y=-5.0, yaw=0.0), tracks=tracks, obstacles=obs)


GLOBAL = SpaceParams(frame="global")


def test_grid_size_eq4_eq5():
    # N = (x_max - x_min + 2 x_off)/Δ + 1: extent 1.0, offsets 1.5, Δ 0.5 -> (1 + 3)/0.5 + 1 = 9
    assert grid_size(1.0, 1.5, 0.5) == 9
    # exact multiples stay exact despite float noise: (0.3 + 0.2 + 0.4 ... ) style extents
    assert grid_size(0.1 + 0.2 + 0.2, 1.5, 0.5) == 8  # (0.5 + 3)/0.5 + 1 = 8
    # a non-integer count rounds up so the grid reaches x_max + x_off: (0.8 + 3)/0.5 = 7.6 -> 8, + 1
    assert grid_size(0.8, 1.5, 0.5) == 9
    assert grid_size(0.0, 0.0, 0.5) == 1


def test_eq3_cell_centres_in_global_frame_hand_computed():
    # Members at (2, 1) and (3, 2): x_min=2, x_max=3, y_min=1, y_max=2.
    sp = build_space(scene(person(1, 2.0, 1.0), person(2, 3.0, 2.0)), Group(frozenset({1, 2}), 0.0), GLOBAL)
    assert sp.frame == "global"
    assert (sp.n_cols, sp.n_rows) == (9, 9)  # (1 + 3)/0.5 + 1 for both axes
    # q_{n,m} = [x_min + (n-1)Δ - x_off, y_min + (m-1)Δ - y_off]
    c = sp.cell(row=1, col=1)
    assert (c.x, c.y) == pytest.approx((0.5, -0.5))
    c = sp.cell(row=3, col=5)  # n=5, m=3
    assert (c.x, c.y) == pytest.approx((2.0 + 4 * 0.5 - 1.5, 1.0 + 2 * 0.5 - 1.5))
    c = sp.cell(row=9, col=9)
    assert (c.x, c.y) == pytest.approx((4.5, 3.5))  # x_max + x_off, y_max + y_off
    assert sp.centres.shape == (9, 9, 2)


def test_paper_parameters_are_the_defaults():
    p = SpaceParams()
    assert (p.delta_m, p.x_offset_m, p.y_offset_m, p.frame) == (0.5, 1.5, 1.5, "heading")


def test_heading_frame_columns_run_along_the_walk():
    # Two people abreast walking +y (north): heading frame x = north, y = west.
    tr = (person(1, 0.0, 0.0, 0.0, 1.2), person(2, 1.0, 0.0, 0.0, 1.2))
    sp = build_space(scene(*tr), frozenset({1, 2}))
    assert sp.frame == "heading" and sp.yaw == pytest.approx(math.pi / 2)
    # Along the heading the group has no extent, across it 1 m: N = 3/0.5 + 1 = 7, M = 4/0.5 + 1 = 9.
    assert (sp.n_cols, sp.n_rows) == (7, 9)
    front = sp.cell(row=5, col=sp.n_cols)  # middle row, last column: ahead of the group
    back = sp.cell(row=5, col=1)
    assert front.y == pytest.approx(1.5) and back.y == pytest.approx(-1.5)
    assert front.x == pytest.approx(0.5) and back.x == pytest.approx(0.5)
    # Row 1 is on the group's right (east when walking north), row M on its left.
    assert sp.cell(1, 4).x > 1.0 + 1.4 and sp.cell(sp.n_rows, 4).x < -1.4


def test_standing_group_falls_back_to_global_frame_and_heading_override():
    tr = (person(1, 0.0, 0.0), person(2, 1.0, 0.5))
    sp = build_space(scene(*tr), frozenset({1, 2}))
    assert sp.frame == "global" and sp.yaw == 0.0 and sp.heading is None
    turned = build_space(scene(*tr), frozenset({1, 2}), heading=math.pi)
    assert turned.frame == "heading" and turned.yaw == pytest.approx(math.pi)


def test_global_frame_option_ignores_heading():
    tr = (person(1, 0.0, 0.0, 0.0, 1.0), person(2, 1.0, 0.0, 0.0, 1.0))
    sp = build_space(scene(*tr), frozenset({1, 2}), GLOBAL, heading=1.0)
    assert sp.frame == "global" and sp.yaw == 0.0


def test_local_odom_round_trip_and_index_of():
    tr = (person(1, 3.0, 4.0, 0.7, 0.7), person(2, 3.5, 3.2, 0.7, 0.7), person(3, 2.2, 4.1, 0.7, 0.7))
    sp = build_space(scene(*tr), frozenset({1, 2, 3}))
    for r in (1, 3, sp.n_rows):
        for c in (1, 2, sp.n_cols):
            cell = sp.cell(r, c)
            assert sp.index_of((cell.x, cell.y)) == (r, c)
            local = sp.to_local(np.array([cell.x, cell.y]))
            assert tuple(local) == pytest.approx(sp.local_of_cell(r, c))
            assert tuple(sp.to_odom(local)) == pytest.approx((cell.x, cell.y))
    assert sp.index_of((100.0, 100.0)) is None
    with pytest.raises(ValueError, match="outside"):
        sp.cell(0, 1)
    with pytest.raises(ValueError, match="outside"):
        sp.cell(1, sp.n_cols + 1)


def test_per_cell_distances_and_unsafe_flags():
    members = (person(1, 0.0, 0.0), person(2, 0.0, 1.0))
    stranger = person(7, 1.5, 0.0)
    wall = [[x, -1.0] for x in np.arange(-2.0, 2.01, 0.1)]
    sp = build_space(scene(*members, stranger, obstacles=wall), frozenset({1, 2}), GLOBAL)
    # Cell (row, col) with centre (0, -1.5): 1.5 m from member 1, 0.5 m from the wall.
    rc = sp.index_of((0.0, -1.5))
    assert rc is not None
    r, c = rc
    assert sp.member_distance[r - 1, c - 1] == pytest.approx(1.5)
    assert sp.obstacle_distance[r - 1, c - 1] == pytest.approx(0.5, abs=1e-6)
    assert sp.unsafe[r - 1, c - 1]  # 0.5 < obstacle clearance 0.6
    # The stranger counts for person distance and safety, not for member distance.
    r, c = sp.index_of((1.5, 0.0))
    assert sp.person_distance[r - 1, c - 1] == pytest.approx(0.0)
    assert sp.member_distance[r - 1, c - 1] == pytest.approx(1.5)
    assert sp.occupied[r - 1, c - 1] and sp.unsafe[r - 1, c - 1]
    # A cell 1.5 m left of the group and far from everything is safe.
    r, c = sp.index_of((-1.5, 0.5))
    assert not sp.unsafe[r - 1, c - 1] and sp.is_safe(r, c)
    safe = sp.safe_cells()
    assert all(sp.is_safe(cl.row, cl.col) for cl in safe)
    assert len(safe) == int((~sp.unsafe).sum())
    # Unsafe is exactly the clearance rule plus "behind an obstacle".
    expect = (sp.person_distance < 1.0) | (sp.obstacle_distance < 0.6) | sp.blocked
    assert np.array_equal(sp.unsafe, expect)


def test_cells_behind_an_obstacle_are_blocked():
    members = (person(1, 0.0, 0.0), person(2, 0.0, 1.0))
    wall = [[x, -0.7] for x in np.arange(-2.0, 2.01, 0.1)]
    sp = build_space(scene(*members, obstacles=wall), frozenset({1, 2}), GLOBAL)
    # (0, -1.5) is 0.8 m from the wall (clear of it) but behind it, seen from the centroid.
    for xy in ((0.0, -1.5), (-1.5, -1.5)):
        r, c = sp.index_of(xy)
        assert sp.obstacle_distance[r - 1, c - 1] >= 0.6 - 1e-9
        assert sp.blocked[r - 1, c - 1] and sp.unsafe[r - 1, c - 1]
    r, c = sp.index_of((-1.5, 0.5))
    assert not sp.blocked[r - 1, c - 1] and sp.is_safe(r, c)


def test_no_obstacles_means_infinite_obstacle_distance():
    sp = build_space(scene(person(1, 0.0, 0.0)), frozenset({1}))
    assert np.isinf(sp.obstacle_distance).all()
    assert (sp.n_cols, sp.n_rows) == (7, 7)


def test_errors():
    with pytest.raises(ValueError, match="no member"):
        build_space(scene(person(1, 0.0, 0.0)), frozenset({5}))
    with pytest.raises(ValueError, match="frame"):
        SpaceParams(frame="polar")
    with pytest.raises(ValueError, match="delta"):
        SpaceParams(delta_m=0.0)


def test_the_space_moves_with_its_group_and_stands_with_it():
    walking = build_space(scene(person(1, 0.0, 0.0, 1.2, 0.1), person(2, 0.0, 0.8, 1.0, -0.1)), frozenset({1, 2}))
    assert walking.velocity == pytest.approx((1.1, 0.0))  # the members' mean: the cells' velocity (a goal's)
    standing = build_space(scene(person(1, 0.0, 0.0, 0.05, 0.0), person(2, 0.0, 0.8, 0.0, 0.04)), frozenset({1, 2}))
    assert standing.velocity == (0.0, 0.0)  # below still_speed_mps: noise, the cells stay put
