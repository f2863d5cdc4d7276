"""The geometric reasoner's cell choice: hard rules, the cost's preferences and its hysteresis."""

from __future__ import annotations

import numpy as np
import pytest
from reasoning_helpers import walking_track

from bt_companion.model import Group, RobotState, Scene
from bt_companion.reasoning.geometric import CellParams, GeometricReasoner, cell_costs
from bt_companion.space import build_space

T = 10.0
G = Group(frozenset({1, 2, 3}), T)


def scene(*extra, obstacles=None, robot_y: float = -1.5, vx: float = 1.1) -> Scene:
    members = (walking_track(1, 10.0, 0.0, vx, 0.0), walking_track(2, 10.0, 0.8, vx, 0.0),
               walking_track(3, 10.0, -0.8, vx, 0.0))
    obs = np.zeros((0, 2)) if obstacles is None else np.asarray(obstacles, dtype=float)
    return Scene(t=T, robot=RobotState(t=T, x=10.0, y=robot_y, yaw=0.0, vx=vx), tracks=members + extra,
                 obstacles=obs)


def choose(sc: Scene, previous=None, group: Group = G):
    space = build_space(sc, group)
    ans = GeometricReasoner().select_cell(sc, group, space, previous)
    return ans, space


def local(space, cell):
    return space.to_local(np.array([cell.x, cell.y]))


def test_beside_the_group_abreast_on_the_robots_side():
    ans, space = choose(scene(robot_y=-1.8))
    assert ans.ok and ans.backend == "geometric" and ans.latency_s < 0.5
    u, v = local(space, ans.cell)
    assert space.is_safe(ans.cell.row, ans.cell.col)
    assert v < -0.8 - 0.9  # right of the rightmost member (y = -0.8), about a metre out
    assert abs(u) <= 0.5  # abreast, not ahead or behind
    ans_l, space_l = choose(scene(robot_y=1.8))
    assert local(space_l, ans_l.cell)[1] > 0.8 + 0.9


def test_never_in_front_of_the_walking_group_nor_between_members():
    sc = scene()
    space = build_space(sc, G)
    costs, why = cell_costs(sc, G, space, None, CellParams())
    loc = space.to_local(space.centres)
    ahead = (loc[..., 0] > 0.25) & (np.abs(loc[..., 1]) <= 0.8 + 0.5)
    assert np.isinf(costs[ahead]).all()
    assert np.isinf(costs[space.unsafe]).all()
    assert "ahead of the group" in why
    # Two members 3 m apart: the cell midway between them is excluded although it is safe.
    wide = Scene(t=T, robot=sc.robot, tracks=(walking_track(1, 10.0, 1.5, 1.1, 0.0),
                                              walking_track(2, 10.0, -1.5, 1.1, 0.0)))
    g2 = Group(frozenset({1, 2}), T)
    sp2 = build_space(wide, g2)
    mid = sp2.index_of((10.0, 0.0))
    assert sp2.is_safe(*mid)
    c2, _ = cell_costs(wide, g2, sp2, None, CellParams())
    assert np.isinf(c2[mid[0] - 1, mid[1] - 1])


def test_prefers_the_freer_side():
    wall = [[x, -2.9] for x in np.arange(6.0, 14.0, 0.1)]  # a wall 2.1 m right of the group
    ans, space = choose(scene(obstacles=wall, robot_y=-1.6))
    assert local(space, ans.cell)[1] > 0.8  # goes left although the robot is on the right


def test_hysteresis_no_swinging_sides():
    ans, space = choose(scene(robot_y=1.8))
    prev = ans.cell
    assert local(space, prev)[1] > 0
    # The robot has drifted to the right side; a slight preference for the right is not
    # enough to swing over while the left slot is still fine.
    for _ in range(5):
        ans, space = choose(scene(robot_y=-2.5), previous=prev)
        assert local(space, ans.cell)[1] > 0
        prev = ans.cell
    assert "kept previous slot" in ans.reasoning
    # A wall closing in on the left: first the robot drops back a little on its side ...
    wall = [[x, 2.2] for x in np.arange(6.0, 14.0, 0.1)]
    ans, space = choose(scene(obstacles=wall, robot_y=-2.5), previous=prev)
    u, v = local(space, ans.cell)
    assert v > 0 and u < 0 and space.is_safe(ans.cell.row, ans.cell.col)
    # ... and once there is no room beside the group on the left, it falls in behind (as in a
    # narrow passage) rather than squeezing or crossing in front of the group.
    wall = [[x, 1.6] for x in np.arange(6.0, 14.0, 0.1)]
    ans, space = choose(scene(obstacles=wall, robot_y=-2.5), previous=ans.cell)
    u, v = local(space, ans.cell)
    assert space.is_safe(ans.cell.row, ans.cell.col)
    assert u < -0.9 or v < -0.8


def test_yields_to_an_approaching_newcomer():
    ans, _ = choose(scene(robot_y=-1.8))
    prev = ans.cell
    # Someone comes in from the right side towards the robot's slot at 1.2 m/s, 1 s away.
    newcomer = walking_track(4, prev.x - 1.1, prev.y - 1.2, 1.1, 1.2)
    ans2, _ = choose(scene(newcomer, robot_y=-1.8), previous=prev)
    d_future = np.hypot(ans2.cell.x - (newcomer.x + newcomer.vx), ans2.cell.y - (newcomer.y + newcomer.vy))
    assert d_future >= 0.9
    assert (ans2.cell.row, ans2.cell.col) != (prev.row, prev.col)


def test_standing_group_gets_a_cell_around_it():
    sc = scene(vx=0.0)
    ans, space = choose(sc)
    assert space.frame == "global" and ans.ok
    d = space.member_distance[ans.cell.row - 1, ans.cell.col - 1]
    assert 0.99 <= d <= 1.6


def test_no_admissible_cell_is_an_error_answer():
    crowd = tuple(walking_track(20 + k, 10.0 + dx, dy, 1.1, 0.0)
                  for k, (dx, dy) in enumerate((dx, dy) for dx in np.arange(-3, 3.1, 0.9)
                                               for dy in np.arange(-3, 3.1, 0.9)))
    ans, _ = choose(scene(*crowd))
    assert not ans.ok and ans.cell is None and "grid" in ans.error


def test_moves_in_steps_while_the_previous_slot_is_fine():
    sc = scene(robot_y=-1.8)
    space = build_space(sc, G)
    # A previous answer (e.g. a VLM's) 1.5 m behind the right-hand slot: still admissible.
    prev_rc = space.index_of(space.to_odom(np.array([-1.5, -2.0])))
    assert space.is_safe(*prev_rc)
    prev = space.cell(*prev_rc)
    ans = GeometricReasoner().select_cell(sc, G, space, prev)
    step = np.hypot(ans.cell.x - prev.x, ans.cell.y - prev.y)
    assert 0.0 < step <= 1.0 + 1e-9
    assert local(space, ans.cell)[0] > local(space, prev)[0]  # towards abreast


@pytest.mark.parametrize("value", ["x", float("nan"), float("inf"), True, None])
def test_bad_geometric_params_are_config_errors(value):
    from bt_companion.errors import ConfigError
    from bt_companion.reasoning.geometric import GeometricReasoner

    with pytest.raises(ConfigError, match="parameter 'front_margin_m' must be a finite number"):
        GeometricReasoner(front_margin_m=value)


def test_image_px_checked():
    from bt_companion.errors import ConfigError
    from bt_companion.reasoning import profiles

    config = {"reasoners": {"v": {"backend": "openai", "base_url": "http://127.0.0.1:9/v1", "model": "m",
                                  "image_px": "abc"}}}
    with pytest.raises(ConfigError, match=r"image_px must be an integer in 64\.\.4096"):
        profiles.build_reasoner(profiles.resolve_profile(config, "v"))
