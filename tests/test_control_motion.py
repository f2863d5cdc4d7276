"""Motion model and costmap: the closed-form rollout equals the step-by-step model."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bt_companion.control.costmap import LETHAL, CostmapConfig, LocalCostmap
from bt_companion.control.motion import MotionLimits, brake_accelerations, rollout, step_pose


def _reference(accel: np.ndarray, v0: np.ndarray, pose0, dt: float, lim: MotionLimits) -> np.ndarray:
    """The same model with a Python loop: integrator, velocity clamp, Euler pose (float64)."""
    integ = v0.astype(float).copy()
    pose = pose0
    out = []
    for a in accel:
        integ = integ + a * dt
        v = np.clip(integ, lim.v_min, lim.v_max)
        pose = step_pose(pose, v, dt)
        out.append(pose)
    return np.array(out)


def test_rollout_matches_step_by_step_model():
    lim = MotionLimits()
    rng = np.random.default_rng(3)
    k, t, dt = 16, 30, 0.1
    accel = np.clip(rng.normal(0, 2.0, (3, k, t)), -lim.a_max[:, None, None], lim.a_max[:, None, None])
    v0 = np.array([0.8, -0.2, 0.3])
    pose0 = (1.0, -2.0, 0.7)
    col = lambda v: torch.tensor(v, dtype=torch.float32).view(3, 1, 1)  # noqa: E731
    out = rollout(torch.tensor(accel, dtype=torch.float32), col(v0), pose0, dt, lim.v_min, lim.v_max)
    for i in range(k):
        ref = _reference(accel[:, i].T, v0, pose0, dt, lim)
        np.testing.assert_allclose(out["x"][i].numpy(), ref[:, 0], atol=2e-4)
        np.testing.assert_allclose(out["y"][i].numpy(), ref[:, 1], atol=2e-4)
        np.testing.assert_allclose(out["yaw"][i].numpy(), ref[:, 2], atol=2e-4)


def test_rollout_respects_velocity_and_acceleration_limits():
    lim = MotionLimits()
    rng = np.random.default_rng(4)
    dt = 0.1
    accel = np.clip(rng.normal(0, 5.0, (3, 64, 30)), -lim.a_max[:, None, None], lim.a_max[:, None, None])
    col = lambda v: torch.tensor(v, dtype=torch.float32).view(3, 1, 1)  # noqa: E731
    v0 = np.array([1.5, 0.9, -1.4])
    out = rollout(torch.tensor(accel, dtype=torch.float32), col(v0), (0.0, 0.0, 0.0), dt, lim.v_min, lim.v_max)
    v = out["v"].numpy()
    assert np.all(v <= lim.v_max[:, None, None] + 1e-6) and np.all(v >= lim.v_min[:, None, None] - 1e-6)
    dv = np.diff(np.concatenate([np.broadcast_to(v0[:, None, None], (3, 64, 1)), v], axis=2), axis=2)
    assert np.all(np.abs(dv) <= lim.a_max[:, None, None] * dt + 1e-5)


def test_brake_stops_as_fast_as_the_limits_allow():
    lim = MotionLimits()
    v0 = np.array([1.0, -0.5, 0.9])
    a = brake_accelerations(v0, lim, 0.1, 30)
    assert np.all(np.abs(a) <= lim.a_max + 1e-12)
    v = v0 + np.cumsum(a * 0.1, axis=0)
    np.testing.assert_allclose(v[-1], 0.0, atol=1e-12)
    assert np.allclose(v[4, 0], 0.0) and not np.allclose(v[3, 0], 0.0)  # 1.0 m/s at 2 m/s^2: 0.5 s


def test_limits_reject_nonsense():
    with pytest.raises(ValueError, match="vx_max"):
        MotionLimits(vx_max=0.0)
    with pytest.raises(ValueError, match="vx_min"):
        MotionLimits(vx_min=0.5)


def test_admissible_box_is_never_empty():
    lim = MotionLimits()
    lo, hi = lim.admissible_box(np.array([3.0, 0.0, 0.0]), 0.1)  # measured above the limit
    assert np.all(lo <= hi)
    assert hi[0] == pytest.approx(lim.vx_max)


def test_costmap_inflates_points_by_the_robot_radius():
    cfg = CostmapConfig(size_m=6.0, resolution_m=0.1, robot_radius_m=0.4)
    cm = LocalCostmap.from_points(np.array([[1.0, 0.0]]), (0.0, 0.0), cfg)
    assert cm.values_at(np.array([[1.0, 0.0]]))[0] == LETHAL
    assert cm.values_at(np.array([[1.0, 0.3]]))[0] == LETHAL
    assert cm.values_at(np.array([[1.0, 0.6]]))[0] < 50
    assert cm.values_at(np.array([[1.0, 2.0]]))[0] == 0
    assert cm.values_at(np.array([[50.0, 0.0]]))[0] == 0  # outside the window: unknown is free


def test_costmap_sees_points_just_outside_its_window():
    cfg = CostmapConfig(size_m=4.0, resolution_m=0.1, robot_radius_m=0.4)
    cm = LocalCostmap.from_points(np.array([[2.2, 0.0]]), (0.0, 0.0), cfg)  # window ends at x = 2
    assert cm.values_at(np.array([[1.95, 0.0]]))[0] == LETHAL


def test_costmap_rejects_bad_points():
    with pytest.raises(ValueError, match="shape"):
        LocalCostmap.from_points(np.zeros((3, 1)), (0.0, 0.0))
    assert LocalCostmap.from_points(np.zeros((0, 2)), (0.0, 0.0)).grid.max() == 0


def test_padded_indicator_has_a_zero_border():
    cm = LocalCostmap.from_points(np.array([[0.0, 0.0]]), (0.0, 0.0), CostmapConfig(size_m=2.0))
    ind = cm.padded_indicator(50)
    assert ind.shape == (cm.shape[0] + 2, cm.shape[1] + 2)
    assert ind[0].max() == 0 and ind[-1].max() == 0 and ind[:, 0].max() == 0 and ind[:, -1].max() == 0
    assert ind.sum() == (cm.grid >= 50).sum()
