"""The CBF shield: exact projection onto the admissible commands that keep the condition."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from bt_companion.control.cbf import barrier, cbf_margin, predict_people, shield
from bt_companion.control.costmap import LocalCostmap
from bt_companion.model import Track

DT, R, GAMMA = 0.1, 1.0, 0.2


def _brute_force(nominal, box, pose0, people0, people1, n=201):
    """Nearest admissible (vx, vy) on a fine grid that keeps every condition, or None."""
    lo, hi = box
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n))
    u = np.stack([gx.ravel(), gy.ravel()], axis=1)
    c, s = math.cos(pose0[2]), math.sin(pose0[2])
    p0 = np.array(pose0[:2])
    p1 = p0[None, :] + DT * np.stack([c * u[:, 0] - s * u[:, 1], s * u[:, 0] + c * u[:, 1]], axis=1)
    h0 = barrier(p0, people0, R)
    d = p1[:, None, :] - people1[None, :, :]
    ok = np.all(np.einsum("npk,npk->np", d, d) - R * R - (1 - GAMMA) * h0[None, :] >= 0, axis=1)
    if not ok.any():
        return None
    dist = np.linalg.norm(u[ok] - nominal[None, :2], axis=1)
    return float(dist.min())


def _next(pose0, cmd):
    c, s = math.cos(pose0[2]), math.sin(pose0[2])
    return np.array([pose0[0] + DT * (c * cmd[0] - s * cmd[1]), pose0[1] + DT * (s * cmd[0] + c * cmd[1])])


def test_a_safe_nominal_passes_unchanged():
    box = (np.array([-0.6, -1.0, -1.5]), np.array([1.6, 1.0, 1.5]))
    nominal = np.array([1.0, 0.0, 0.2])
    res = shield(nominal, box, (0.0, 0.0, 0.0), np.array([[5.0, 5.0]]), np.array([[5.0, 5.0]]), DT, R, GAMMA)
    assert not res.active and res.feasible
    np.testing.assert_array_equal(res.command, nominal)


def test_driving_into_a_person_is_repaired_to_the_nearest_safe_command():
    box = (np.array([0.2, -0.5, -1.5]), np.array([1.2, 0.5, 1.5]))
    pose0 = (0.0, 0.0, 0.0)
    people0, people1 = np.array([[1.5, 0.05]]), np.array([[1.48, 0.05]])
    nominal = np.array([1.2, 0.0, 0.3])
    res = shield(nominal, box, pose0, people0, people1, DT, R, GAMMA)
    assert res.active and res.feasible
    assert res.command[2] == nominal[2]  # the yaw rate does not move the first position
    margin = cbf_margin(np.zeros(2), _next(pose0, res.command), people0, people1, R, GAMMA)
    assert margin.min() >= -1e-9
    best = _brute_force(nominal, box, pose0, people0, people1)
    assert np.linalg.norm(res.command[:2] - nominal[:2]) <= best + 1e-9


def test_no_admissible_command_violates_least_and_says_so():
    box = (np.array([0.9, -0.05, -1.5]), np.array([1.1, 0.05, 1.5]))  # fast and cannot turn away
    res = shield(np.array([1.0, 0.0, 0.0]), box, (0.0, 0.0, 0.0),
                 np.array([[1.05, 0.0]]), np.array([[0.95, 0.0]]), DT, R, GAMMA)
    assert not res.feasible and res.active
    brake = shield(np.array([0.9, 0.0, 0.0]), (np.array([0.9, 0.0, -1.5]), np.array([0.9, 0.0, 1.5])),
                   (0.0, 0.0, 0.0), np.array([[1.05, 0.0]]), np.array([[0.95, 0.0]]), DT, R, GAMMA)
    assert res.min_margin >= brake.min_margin  # never worse than the admissible command nearest to rest
    assert np.all(res.command >= box[0] - 1e-12) and np.all(res.command <= box[1] + 1e-12)


def test_a_person_walking_at_a_standing_robot_is_evaded_not_waited_for():
    box = (np.array([-0.2, -0.2, -0.3]), np.array([0.2, 0.2, 0.3]))  # nearly stopped
    person0, person1 = np.array([[0.0, -1.0]]), np.array([[0.0, -0.86]])  # 1.4 m/s straight at us
    res = shield(np.zeros(3), box, (0.0, 0.0, 0.0), person0, person1, DT, R, GAMMA)
    assert not res.feasible
    assert res.command[1] > 0.1  # steps away (+y) instead of standing in the way


def test_costmap_blocks_a_candidate_when_another_is_safe():
    # a person ahead-left pushes the command right, where a wall waits; stopping stays free
    wall = np.array([[x, -0.6] for x in np.arange(-1.0, 2.0, 0.05)])
    cm = LocalCostmap.from_points(wall, (0.0, 0.0))
    box = (np.array([-0.2, -0.6, -1.0]), np.array([1.0, 0.6, 1.0]))
    args = (np.array([1.0, 0.0, 0.0]), box, (0.0, 0.0, 0.0), np.array([[1.1, 0.3]]), np.array([[1.08, 0.3]]),
            DT, R, GAMMA)
    blind = shield(*args)
    assert cm.blocked(_next((0.0, 0.0, 0.0), blind.command)[None, :], 50)[0]  # the wall matters here
    res = shield(*args, costmap=cm, tau=50)
    assert res.feasible
    assert not cm.blocked(_next((0.0, 0.0, 0.0), res.command)[None, :], 50)[0]


def test_people_are_predicted_from_their_own_time_stamps():
    tracks = (Track(id=1, t=0.8, x=1.0, y=0.0, vx=1.0, vy=-0.5),)
    pred = predict_people(tracks, t0=1.0, dt=0.1, horizon=3)
    np.testing.assert_allclose(pred[0, 0], [1.2, -0.1])
    np.testing.assert_allclose(pred[0, 3], [1.5, -0.25])


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0), st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)),
             min_size=1, max_size=4),
    st.floats(-0.6, 1.6), st.floats(-1.0, 1.0), st.floats(-math.pi, math.pi),
    st.floats(-0.6, 1.6), st.floats(-1.0, 1.0),
)
# found by Hypothesis: an edge crossing a circle at a grazing angle, where the outset candidates alone
# were 1.1e-6 m/s beyond the grid's best (the shield now also tries the points on the circle itself)
@example(people=[(0.0, 0.89, -0.13304899042220386, 0.0)], v0x=0.0, v0y=0.0, yaw=0.3603109565604432, nx=0.0, ny=0.0)
def test_shield_is_exact_against_a_brute_force_grid(people, v0x, v0y, yaw, nx, ny):
    """The shield's command is the nearest safe one: no point of a fine grid is nearer and safe."""
    people0 = np.array([[p[0], p[1]] for p in people])
    people1 = people0 + DT * np.array([[p[2], p[3]] for p in people])
    lo = np.array([max(-0.6, v0x - 0.2), max(-1.0, v0y - 0.2), -1.5])
    hi = np.array([min(1.6, v0x + 0.2), min(1.0, v0y + 0.2), 1.5])
    nominal = np.clip(np.array([nx, ny, 0.0]), lo, hi)
    pose0 = (0.0, 0.0, yaw)
    res = shield(nominal, (lo, hi), pose0, people0, people1, DT, R, GAMMA)
    grid = _brute_force(nominal, (lo, hi), pose0, people0, people1)
    assert np.all(res.command >= lo - 1e-9) and np.all(res.command <= hi + 1e-9)
    if res.feasible:
        margin = cbf_margin(np.zeros(2), _next(pose0, res.command), people0, people1, R, GAMMA)
        assert margin.min() >= -1e-7
        if grid is not None:
            assert np.linalg.norm(res.command[:2] - nominal[:2]) <= grid + 1e-7
    else:
        assert grid is None  # the grid finds nothing the shield missed
