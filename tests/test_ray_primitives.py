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


def _segment_inside(a: np.ndarray, e: np.ndarray, r: float):
    """Whether world points lie within r of the segment from a to a + e (a sphere where e == 0)."""
    ee = float(e @ e)

    def inside(px, py, pz):
        p = np.stack([px, py, pz], axis=1) - a
        t = np.clip(p @ e / ee, 0.0, 1.0) if ee > 0 else np.zeros(len(p))
        d = p - t[:, None] * e
        return (d * d).sum(axis=1) <= r * r

    return inside


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_general_capsule_entry_matches_marching(seed):
    """Tilted segments of any direction (swinging legs and arms), spheres (length 0), rays aimed at them."""
    rng = np.random.default_rng(seed)
    x, y, z = rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(0.0, 1.8)
    a = np.array([rng.uniform(1.0, 2.5) * rng.choice([-1, 1]), rng.uniform(-1.5, 1.5), rng.uniform(0.0, 1.8)])
    e = rng.normal(0.0, 0.5, 3) * (seed % 6 != 0)  # one in six a sphere
    r = rng.uniform(0.04, 0.35)
    ca, sa, tn = _rays(rng, 50)
    target = a + rng.uniform(0, 1, (35, 1)) * e + rng.normal(0, 1.2 * r, (35, 3)) - (x, y, z)
    hz = np.hypot(target[:, 0], target[:, 1])
    ca[:35], sa[:35], tn[:35] = target[:, 0] / hz, target[:, 1] / hz, target[:, 2] / hz
    got = rp.capsule_entry(a[0] - x, a[1] - y, a[2] - z, e[0], e[1], e[2], ca, sa, tn, r)
    _agree(got, _march(_segment_inside(a, e, r), x, y, z, ca, sa, tn))
    assert np.isfinite(got).sum() >= 5  # the aimed rays do hit


def test_general_capsule_entry_matches_the_upright_capsule_and_the_sphere():
    rng = np.random.default_rng(11)
    ca, sa, tn = _rays(rng, 2000)
    aim = np.arctan2(0.2 - rng.uniform(-0.4, 0.4, 2000), 2.0)
    ca, sa = np.cos(aim), np.sin(aim)
    one = np.ones(1)
    upright = rp.upright_capsules(0.0, 0.0, 0.9, ca, sa, tn, 2.0 * one, 0.2 * one, 0.15 * one, 0.4 * one,
                                  1.3 * one)[0]
    general = rp.capsule_entry(2.0, 0.2, 0.4 - 0.9, 0.0, 0.0, 0.9, ca, sa, tn, 0.15)
    flipped = rp.capsule_entry(2.0, 0.2, 1.3 - 0.9, 0.0, 0.0, -0.9, ca, sa, tn, 0.15)  # the same segment reversed
    assert np.isfinite(upright).sum() > 200
    assert np.array_equal(np.isfinite(general), np.isfinite(upright))
    assert np.allclose(general[np.isfinite(general)], upright[np.isfinite(upright)], atol=1e-9)
    assert np.allclose(np.nan_to_num(flipped, posinf=-1), np.nan_to_num(general, posinf=-1), atol=1e-9)
    sphere = rp.sphere_entry(2.0, 0.2, 0.1, ca, sa, tn, 0.15)
    point = rp.capsule_entry(2.0, 0.2, 0.1, 0.0, 0.0, 0.0, ca, sa, tn, 0.15)
    assert np.allclose(np.nan_to_num(point, posinf=-1), np.nan_to_num(sphere, posinf=-1), atol=1e-12)


def test_general_capsule_entry_from_inside_grazing_and_parallel():
    one = np.ones(3)
    # a capsule lying along x from (1, 0, 0) to (3, 0, 0), radius 0.2; level rays along +x from the sensor
    ca, sa, tn = np.array([1.0, 1.0, 1.0]), np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.0])
    # parallel to the axis: on it (enters the near ball at 0.8), 0.19 off it (the ball, later), 0.21 off (miss)
    h = rp.capsule_entry(1.0 * one, np.array([0.0, 0.19, 0.21]), 0.0 * one, 2.0, 0.0, 0.0, ca, sa, tn, 0.2)
    assert h[0] == pytest.approx(0.8) and h[1] == pytest.approx(1.0 - math.sqrt(0.2**2 - 0.19**2))
    assert np.isinf(h[2])
    # grazing: a ray across the capsule's side at exactly the radius touches it; a hair outside misses
    g = rp.capsule_entry(np.array([1.0, 1.0]), np.array([-2.0, -2.0]), np.array([0.2, 0.2 + 1e-6]),
                         0.0, 0.0, 2.0, np.array([0.0, 0.0]), np.array([1.0, 1.0]), np.array([0.0, 0.0]), 0.2)
    assert g[0] == pytest.approx(2.0 - 1.0 + 0.0, abs=1e-3) or np.isinf(g[0])
    assert np.isinf(g[1])
    # from inside (in the middle, and in an end ball): inf, or the value asked for
    for start in ((2.0, 0.05, 0.0), (0.9, 0.0, 0.05), (3.15, 0.0, 0.0)):
        ax, ay, az = 1.0 - start[0], -start[1], -start[2]
        assert np.isinf(rp.capsule_entry(ax, ay, az, 2.0, 0.0, 0.0, ca[:1], sa[:1], tn[:1], 0.2))[0]
        assert rp.capsule_entry(ax, ay, az, 2.0, 0.0, 0.0, ca[:1], sa[:1], tn[:1], 0.2, inside=0.0)[0] == 0.0
    # just outside an end ball, looking away from it: no entry, and not "inside"
    out = rp.capsule_entry(1.0 - 3.25, 0.0, 0.0, 2.0, 0.0, 0.0, ca[:1], sa[:1], tn[:1], 0.2, inside=0.0)
    assert np.isinf(out[0])
