"""The closed-form ray entries against brute force: march along random rays, find the first inside point."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bt_companion.sim import ray_primitives as rp

_STEP = 2e-4  # marching step (horizontal metres); entries agree to within it


def _rays(rng: np.random.Generator, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    az = rng.uniform(-math.pi, math.pi, k)
    return np.cos(az), np.sin(az), np.tan(rng.uniform(-0.6, 0.9, k))


def _march(inside, x: float, y: float, z: float, ca: np.ndarray, sa: np.ndarray, tn: np.ndarray,
           h_max: float = 6.0) -> np.ndarray:
    """The first h on a grid of step _STEP at which ``inside`` holds (inf: never up to h_max)."""
    h = np.arange(_STEP, h_max, _STEP)
    out = np.full(len(ca), np.inf)
    for i in range(len(ca)):
        hit = inside(x + h * ca[i], y + h * sa[i], z + h * tn[i])
        if hit.any():
            out[i] = h[np.argmax(hit)]
    return out


def _agree(exact: np.ndarray, marched: np.ndarray) -> None:
    both = np.isfinite(exact) & np.isfinite(marched)
    # a ray that only grazes a shape may be missed by one and met by the other
    assert (np.isfinite(exact) != np.isfinite(marched)).mean() < 0.03
    assert np.all(np.abs(exact[both] - marched[both]) <= 2 * _STEP)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_box_entry_matches_marching(seed):
    rng = np.random.default_rng(seed)
    cx, cy, yaw = rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-math.pi, math.pi)
    hx, hy, z_lo, z_hi = rng.uniform(0.1, 1.0), rng.uniform(0.1, 1.0), 0.0, rng.uniform(0.3, 1.5)
    x, y = cx + rng.choice([-1, 1]) * (hx + hy + 0.5), cy + rng.uniform(-1, 1)
    z = rng.uniform(0.1, 2.0)
    ca, sa, tn = _rays(rng, 60)
    # aim half the rays at the box
    aim = np.arctan2(cy - y, cx - x) + rng.uniform(-0.4, 0.4, 30)
    ca[:30], sa[:30] = np.cos(aim), np.sin(aim)
    c, s = math.cos(yaw), math.sin(yaw)

    def inside(px, py, pz):
        lx, ly = c * (px - cx) + s * (py - cy), -s * (px - cx) + c * (py - cy)
        return (np.abs(lx) <= hx) & (np.abs(ly) <= hy) & (pz >= z_lo) & (pz <= z_hi)

    _agree(rp.upright_box(x, y, z, ca, sa, tn, cx, cy, hx, hy, yaw, z_lo, z_hi), _march(inside, x, y, z, ca, sa, tn))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_capsule_and_sphere_entries_match_marching(seed):
    rng = np.random.default_rng(seed)
    cx, cy = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
    r = rng.uniform(0.05, 0.4, 2)
    z_lo = rng.uniform(0.2, 1.0, 2)
    z_hi = z_lo + np.array([rng.uniform(0.1, 0.8), 0.0])  # the second one is a sphere
    x, y, z = 2.5, rng.uniform(-0.5, 0.5), rng.uniform(0.0, 1.8)
    ca, sa, tn = _rays(rng, 40)
    aim = np.arctan2(cy[rng.integers(0, 2, 30)] - y, cx[rng.integers(0, 2, 30)] - x) + rng.uniform(-0.3, 0.3, 30)
    ca[:30], sa[:30] = np.cos(aim), np.sin(aim)
    got = rp.upright_capsules(x, y, z, ca, sa, tn, cx, cy, r, z_lo, z_hi)
    for j in range(2):
        def inside(px, py, pz, j=j):
            zc = np.clip(pz, z_lo[j], z_hi[j])
            return (px - cx[j]) ** 2 + (py - cy[j]) ** 2 + (pz - zc) ** 2 <= r[j] ** 2

        _agree(got[j], _march(inside, x, y, z, ca, sa, tn))
    sphere = rp.spheres(x, y, z, ca, sa, tn, cx[1:], cy[1:], z_lo[1:], r[1:])[0]
    assert np.allclose(np.where(np.isfinite(sphere), sphere, -1), np.where(np.isfinite(got[1]), got[1], -1))


def test_cylinder_entry_side_and_top_and_miss():
    one = np.ones(1)
    # level ray straight at a 0.3 m cylinder 2 m away meets its side at 1.7 m
    h = rp.upright_cylinders(0.0, 0.0, 0.5, np.array([1.0]), np.array([0.0]), np.array([0.0]), 2 * one, 0 * one,
                             0.3 * one, 0 * one, 1.0 * one)
    assert h[0, 0] == pytest.approx(1.7)
    # a ray from above, falling at 45 deg, meets its top (z = 1) at h = 1 where it is over the top
    h = rp.upright_cylinders(0.0, 0.0, 2.0, np.array([1.0]), np.array([0.0]), np.array([-1.0]), 1.2 * one,
                             0 * one, 0.3 * one, 0 * one, 1.0 * one)
    assert h[0, 0] == pytest.approx(1.0)
    # passing over it, or from inside it: no entry
    over = rp.upright_cylinders(0.0, 0.0, 1.5, np.array([1.0]), np.array([0.0]), np.array([0.0]), 2 * one,
                                0 * one, 0.3 * one, 0 * one, 1.0 * one)
    inside = rp.upright_cylinders(2.0, 0.0, 0.5, np.array([1.0]), np.array([0.0]), np.array([0.0]), 2 * one,
                                  0 * one, 0.3 * one, 0 * one, 1.0 * one)
    assert np.isinf(over[0, 0]) and np.isinf(inside[0, 0])


def test_nearest_capsule_entry_is_the_minimum_over_the_capsules():
    rng = np.random.default_rng(3)
    cx, cy, r = rng.uniform(-0.3, 0.3, 5), rng.uniform(-0.3, 0.3, 5), rng.uniform(0.05, 0.2, 5)
    z_lo = rng.uniform(0.1, 1.5, 5)
    z_hi = z_lo + np.array([0.5, 0.3, 0.0, 0.7, 0.0])
    ca, sa, tn = _rays(rng, 400)
    aim = np.arctan2(-rng.uniform(-0.4, 0.4, 400), -3.0)
    ca, sa = np.cos(aim), np.sin(aim)
    per = rp.upright_capsules(3.0, 0.0, 0.8, ca, sa, tn, cx, cy, r, z_lo, z_hi).min(axis=0)
    assert np.isfinite(per).sum() > 30
    assert np.array_equal(rp.nearest_capsule_entry(3.0, 0.0, 0.8, ca, sa, tn, cx, cy, r, z_lo, z_hi), per)
