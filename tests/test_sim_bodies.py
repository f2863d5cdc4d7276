"""The articulated body model: sizes, proportions, gait swing, and what the LiDAR sees of children and tall adults."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bt_companion.sim import bodies as bm
from bt_companion.sim.lidar import Lidar, LidarConfig
from bt_companion.sim.scenario import parse_scenario
from bt_companion.sim.simulation import SimConfig, Simulation
from bt_companion.sim.world import World

LEGS, ARMS = [0, 1], [5, 6]


def _parts(height, radius, phase=0.0, swing=0.0) -> bm.BodyParts:
    n = np.size(height)
    return bm.body_parts(np.broadcast_to(height, n), np.broadcast_to(radius, n), np.broadcast_to(phase, n),
                         np.broadcast_to(swing, n))


def test_head_top_is_at_the_height_and_the_default_body_is_the_old_one():
    heights = np.array([0.8, 1.1, 1.73, 2.0, 2.4, 0.8, 2.4])
    radii = np.concatenate([bm.radius_for_height(heights[:5]), [0.4, 0.08]])  # the extremes of both ranges too
    parts = _parts(heights, radii)
    assert parts.top() == pytest.approx(heights, abs=1e-12)  # nothing reaches above the head
    head = bm.PART_NAMES.index("head")
    assert parts.az[:, head] + parts.radius[:, head] == pytest.approx(heights, abs=1e-12)
    assert np.all(np.minimum(parts.az, parts.bz) - parts.radius >= -1e-12)  # nor under the ground
    # the default: 1.73 m, 0.225 m half-width, radius from height to the bit
    assert bm.resolve_size(None, None) == (1.73, 0.225)
    assert bm.radius_for_height(1.73) == 0.225
    assert bm.resolve_size(1.1, None) == pytest.approx((1.1, 0.225 * 1.1 / 1.73))
    assert bm.resolve_size(2.0, 0.3) == (2.0, 0.3)
    # standing, its widest reach is the half-width (the arms' and shoulders' outer edges)
    assert _parts(1.73, 0.225).reach() == pytest.approx([0.225])


def _k(name: str) -> int:
    return bm.PART_NAMES.index(name)


def test_proportions_follow_stature_fractions():
    h, w = 1.8, 0.24
    p = _parts(h, w)
    leg, sh, arm, torso, head, neck = (_k(n) for n in ("left_leg", "shoulders", "left_arm", "torso_left", "head",
                                                         "neck"))
    assert p.az[0, leg] == pytest.approx(0.530 * h)  # hips (Drillis & Contini)
    assert p.bz[0, leg] - p.radius[0, leg] == pytest.approx(0.0)  # feet on the ground at rest
    assert p.az[0, sh] + p.radius[0, sh] == pytest.approx(0.818 * h, abs=0.02)  # the shoulder line, 0.818 H
    assert p.bz[0, torso] + p.radius[0, torso] == pytest.approx(0.818 * h)  # the torso's top at it
    assert p.az[0, torso] - p.radius[0, torso] == pytest.approx(0.48 * h)  # the trunk's bottom under the hips
    assert p.bz[0, arm] - p.radius[0, arm] == pytest.approx(0.377 * h)  # fingertips of the hanging arm
    assert 2 * p.radius[0, head] == pytest.approx(0.105 / 1.73 * 2 * h)
    assert p.az[0, head] - p.radius[0, head] == pytest.approx(0.879 * h, abs=0.002)  # chin at ~0.87 H
    # the neck joins the shoulders to the head, narrower than the head
    assert p.az[0, neck] == pytest.approx(p.az[0, sh]) and p.bz[0, neck] == pytest.approx(p.az[0, head])
    assert p.radius[0, neck] < 0.6 * p.radius[0, head]
    # the torso is wider than deep (the old body's rounded oblong), the legs span about the hips
    # (0.191 H, Winter), the arms hang beside the torso, touching it, out to the half-width
    width = 2 * (p.ay[0, torso] + p.radius[0, torso])
    depth = 2 * p.radius[0, torso]
    assert 1.2 < width / depth < 1.6
    assert 2 * (p.ay[0, leg] + p.radius[0, leg]) == pytest.approx(0.191 * h, rel=0.1)
    assert abs(p.ay[0, arm]) - p.radius[0, arm] < width / 2 < abs(p.ay[0, arm])
    assert abs(p.ay[0, arm]) + p.radius[0, arm] == pytest.approx(w)
    # across the shoulders (arms included) the body is the full width, at the head a bit under half
    assert 0.4 < p.radius[0, head] / w < 0.5


def test_parts_scale_with_height_and_radius():
    small, big = _parts(1.0, 0.15), _parts(2.0, 0.15)
    head = _k("head")
    # every radius but the head's (a stature fraction) and the neck's (capped by the head's) is a width
    widths = [k for k in range(bm.N_PARTS) if k not in (head, _k("neck"))]
    # heights scale with stature (parts anchored at stature fractions), widths with the radius only
    for k in (_k("left_leg"), _k("right_leg"), _k("shoulders"), _k("left_arm"), _k("right_arm"), head, _k("neck")):
        assert big.az[0, k] == pytest.approx(2 * small.az[0, k])
    assert big.top() == pytest.approx(2 * small.top())
    assert big.radius[0, widths] == pytest.approx(small.radius[0, widths])
    assert big.radius[0, head] == pytest.approx(2 * small.radius[0, head])
    assert big.ay == pytest.approx(small.ay)
    wide = _parts(1.0, 0.30)
    assert wide.radius[0, widths] == pytest.approx(2 * small.radius[0, widths])
    assert wide.ay == pytest.approx(2 * small.ay)
    assert wide.reach() == pytest.approx(2 * small.reach())
    assert wide.top() == pytest.approx(small.top())


def test_no_swing_standing_and_swing_grows_with_speed():
    assert bm.swing_amplitude(0.0) == 0.0
    speeds = np.array([0.0, 0.05, 0.3, 0.8, 1.1, 1.5, 2.5])
    amp = bm.swing_amplitude(speeds)
    assert np.all(np.diff(amp) > 0) and amp[-1] < bm.MAX_SWING_RAD
    assert amp[1] < 0.003  # a standing person's drift swings nothing visible
    assert amp[3] == pytest.approx(0.5 * bm.MAX_SWING_RAD)
    assert math.radians(15) < amp[4] < math.radians(23)  # ~+-20 deg of hip flexion at 1.1 m/s (Winter)
    # smooth at rest: the slope at 0 is 0
    assert bm.swing_amplitude(1e-4) / 1e-4 < 1e-3
    standing = _parts(1.73, 0.225, phase=1.3, swing=0.0)
    assert np.all(standing.ax == standing.bx)  # every part upright or horizontal at rest
    for sw in (0.1, 0.3):
        walking = _parts(1.73, 0.225, phase=math.pi / 2, swing=sw)
        feet, hands = walking.bx[0, LEGS], walking.bx[0, ARMS]
        assert feet[0] == pytest.approx(-feet[1]) and feet[0] > 0  # the legs in antiphase
        assert np.sign(hands) == pytest.approx(-np.sign(feet))  # each arm opposite to its leg
        leg_len = walking.az[0, 0] - walking.radius[0, 0]
        assert feet[0] == pytest.approx(leg_len * math.sin(sw))
        arm_len = (bm.SHOULDER_AXIS_Z - 0.377) * 1.73 - walking.radius[0, 5]
        assert abs(hands[0]) == pytest.approx(arm_len * math.sin(bm.ARM_SWING_RATIO * sw))
    assert _parts(1.73, 0.225, math.pi / 2, 0.3).reach() > _parts(1.73, 0.225, math.pi / 2, 0.1).reach()


def test_gait_phase_advances_one_cycle_per_stride():
    h = np.array([1.0, 2.0])
    stride = bm.STRIDE_PER_HEIGHT * h
    assert bm.advance_phase(np.zeros(2), 0.5 * stride, h) == pytest.approx([math.pi, math.pi])
    assert bm.advance_phase(np.zeros(2), 0.25 * stride[0] * np.ones(2), h) == pytest.approx([math.pi / 2,
                                                                                             math.pi / 4])
    assert bm.advance_phase(np.full(2, 6.0), np.zeros(2), h) == pytest.approx([6.0, 6.0])


def test_walking_people_swing_and_standing_people_do_not_in_the_sim():
    sc = parse_scenario("""\
format: bt_companion.scenario/1
name: gait
duration_s: 10
world: {bounds_m: {x: [-5, 30], y: [-5, 5]}}
robot: {start: [0.0, -3.0, 0.0]}
people:
  - {id: 1, start: [0.0, 0.0], speed_mps: 1.2, path: [[25, 0]], group: companion, height_m: 1.5}
  - {id: 2, start: [0.0, 2.0], speed_mps: 1.0, path: [[0.0, 2.0]]}
""", "gait.yaml")
    with Simulation(sc, seed=0) as sim:
        walked = np.zeros(2)
        for k in range(1, 81):  # 4 s in physics steps, summing the distance each person moved
            before = sim.people.pos.copy()
            sim.advance_to(0.05 * k)
            walked += np.linalg.norm(sim.people.pos - before, axis=1)
        b = sim.people.bodies()
        assert b.swing[0] > 0.25 and b.swing[1] < 1e-3
        assert b.height_m.tolist() == [1.5, 1.73]
        # the phase went round with the distance walked, one cycle per 0.8 H (several cycles here)
        assert walked[0] / (0.8 * 1.5) > 3
        assert b.phase == pytest.approx(bm.advance_phase(np.zeros(2), walked, b.height_m), abs=1e-9)
        assert b.phase[1] < 0.05  # the standing person was only nudged


SIZES = """\
format: bt_companion.scenario/1
name: sizes
duration_s: 10
world: {bounds_m: {x: [-10, 20], y: [-8, 8]}}
robot: {start: [0.0, 0.0, 0.0]}
people:
  - {id: 1, start: [4.0, 0.8], speed_mps: 1.0, path: [[4.0, 0.8]], group: companion, height_m: 1.1}
  - {id: 2, start: [4.0, -0.8], speed_mps: 1.0, path: [[4.0, -0.8]], height_m: 2.0}
"""


def test_lidar_sees_a_child_and_a_tall_adult_at_their_heights():
    sc = parse_scenario(SIZES, "sizes.yaml")
    tops = {1: [], 2: []}
    with Simulation(sc, seed=0, config=SimConfig(perception="lidar")) as sim:
        for k in range(10):  # ten scans, the pattern turning between them
            sim.advance_to(0.1 * k + 1e-9)
            for pid in (1, 2):
                on = sim.lidar.last_bodies == sim.world.person_bodies[pid]
                tops[pid].append(float(sim.points[on][:, 2].max()) + 0.4)
        # the highest returns over the scans come within a few cm of each one's height, never above it
        child, tall = max(tops[1]), max(tops[2])
        assert 1.04 < child <= 1.1 + 0.06 and 1.92 < tall <= 2.0 + 0.06
        # the body is the child's size: no return above 1.2 m on it, and it is narrower
        assert sim.people.radius_m[0] == pytest.approx(0.225 * 1.1 / 1.73)


def test_dropout_drops_the_configured_share_and_leaves_the_noise_draws_alone():
    sc = parse_scenario(SIZES, "sizes.yaml")
    world = World(sc, [1, 2])
    try:
        xy = np.array([[4.0, 0.8], [4.0, -0.8]])
        full = Lidar(world, LidarConfig(), np.random.default_rng(5))
        lossy = Lidar(world, LidarConfig(dropout=0.3), np.random.default_rng(5), np.random.default_rng(9))
        kept = total = 0
        for k in range(5):
            a = full.scan(0.0, 0.0, 0.4, 0.0, k, xy)
            b = lossy.scan(0.0, 0.0, 0.4, 0.0, k, xy)
            assert np.isin(lossy.last_rays, full.last_rays).all()
            # the kept points are the same points, with the same noise: dropout draws from its own stream
            idx = np.searchsorted(full.last_rays, lossy.last_rays)
            assert np.array_equal(a[idx], b)
            kept += len(b)
            total += len(a)
        assert kept / total == pytest.approx(0.7, abs=0.01)
        with pytest.raises(ValueError, match="dropout"):
            Lidar(world, LidarConfig(dropout=1.0), np.random.default_rng(0))
    finally:
        world.close()


def test_scenario_dropout_reaches_the_sim_lidar():
    sc = parse_scenario(SIZES + "randomize: {lidar_dropout: 0.5}\n", "sizes.yaml")
    with Simulation(parse_scenario(SIZES, "sizes.yaml"), seed=0, config=SimConfig(perception="lidar")) as a, \
            Simulation(sc, seed=0, config=SimConfig(perception="lidar")) as b:
        assert b.lidar.config.dropout == 0.5 and a.lidar.config.dropout == 0.0
        assert len(b.points) == pytest.approx(0.5 * len(a.points), rel=0.05)


def test_contacts_use_each_persons_size():
    """A broad person touches a robot that a narrow one at the same place does not (Bullet's shapes, per size)."""
    base = """\
format: bt_companion.scenario/1
name: touch
duration_s: 5
world: {bounds_m: {x: [-5, 5], y: [-5, 5]}}
robot: {start: [0.0, 0.0, 0.0]}
people:
  - {id: 1, start: [0.0, 2.0], speed_mps: 1.0, path: [[0.0, 2.0]], group: companion, radius_m: RADIUS}
"""
    # put the person 0.55 m beside the robot's centre, 0.26 m from its side (half-width 0.29 m): the
    # near leg's edge (0.44 w out, radius 0.38 w) reaches the robot's side only when w > 0.32 m
    for radius, touching in ((0.2, False), (0.4, True)):
        sc = parse_scenario(base.replace("RADIUS", str(radius)), "touch.yaml")
        with Simulation(sc, seed=0) as sim:
            assert sim.person_reach_m[0] >= radius
            sim.people.pos[0] = (0.0, 0.55)
            sim.people.yaw[0] = 0.0
            sim._place_people()
            assert sim._people_contacts() == ({"person1"} if touching else set()), radius
