"""The simulated world without a tree: base kinematics, contacts, people, events, determinism."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from bt_companion.model import VelocityCommand
from bt_companion.sim.robot import BaseLimits, Robot
from bt_companion.sim.scenario import parse_scenario
from bt_companion.sim.simulation import SimConfig, Simulation


def scenario(people: str, extra: str = "", robot: str = "[0.0, -3.0, 0.0]", duration: float = 20.0):
    text = f"""\
format: bt_companion.scenario/1
name: t
duration_s: {duration}
world: {{bounds_m: {{x: [-5, 30], y: [-6, 6]}}}}
robot: {{start: {robot}}}
people:
{people}
{extra}
"""
    return parse_scenario(text, "t.yaml")


WALKER = "  - {id: 1, start: [0.0, 0.0], speed_mps: 1.2, path: [[10, 0]], group: companion}"


def test_base_respects_speed_and_acceleration_limits():
    r = Robot((0.0, 0.0, 0.0), BaseLimits(max_speed_mps=1.5, max_accel_mps2=1.5))
    speeds = []
    for k in range(40):
        r.command(VelocityCommand(5.0, 0.0, 9.0), t=k * 0.05)
        r.apply(r.propose(k * 0.05, 0.05), 0.05)
        speeds.append(math.hypot(r.vx, r.vy))
    assert speeds[0] == pytest.approx(0.075)  # 1.5 m/s^2 * 0.05 s
    assert max(np.diff(speeds)) <= 0.075 + 1e-9
    assert speeds[-1] == pytest.approx(1.5)
    assert abs(r.wz) <= 2.0 + 1e-9


def test_base_moves_in_body_frame_and_times_out():
    r = Robot((0.0, 0.0, math.pi / 2), BaseLimits(max_accel_mps2=100.0))
    r.command(VelocityCommand(1.0, 0.0, 0.0), t=0.0)
    for k in range(8):  # 0.4 s, within the 0.5 s command timeout
        r.apply(r.propose(k * 0.05, 0.05), 0.05)
    # forward = +y when facing +y; the first step averages 0 and 1 m/s (trapezoid): 0.025 + 7 * 0.05
    assert r.y == pytest.approx(0.375) and abs(r.x) < 1e-6
    for k in range(8, 20):
        r.apply(r.propose(k * 0.05, 0.05), 0.05)
    assert r.vx == 0.0  # watchdog: no fresh command, the base stops


def test_person_walks_path_and_stands_at_the_end():
    with Simulation(scenario(WALKER), seed=0) as sim:
        sim.advance_to(5.0)
        speed = float(np.linalg.norm(sim.people.vel[0]))
        assert 1.0 < speed < 1.4
        sim.advance_to(16.0)
        assert np.linalg.norm(sim.people.pos[0] - [10, 0]) < 0.5
        assert np.linalg.norm(sim.people.vel[0]) < 0.05


def test_appear_and_vanish_on_schedule():
    people = WALKER + "\n  - {id: 2, start: [5.0, 3.0], speed_mps: 1.0, path: [[0, 3]], appears_s: 2, vanishes_s: 4}"
    with Simulation(scenario(people), seed=0) as sim:
        sim.advance_to(1.9)
        assert not sim.people.present[1]
        assert all(t.id != 2 for t in sim.oracle_tracks())
        sim.advance_to(2.5)
        assert sim.people.present[1]
        assert any(t.id == 2 for t in sim.oracle_tracks())
        sim.advance_to(4.5)
        assert not sim.people.present[1]


def test_group_members_stay_together_and_avoid_each_other():
    people = "\n".join(
        f"  - {{id: {i}, start: [0.0, {y}], speed_mps: {v}, path: [[25, {y}]], group: companion}}"
        for i, (y, v) in enumerate([(0.8, 1.0), (0.0, 1.25), (-0.8, 1.1)], start=1))
    with Simulation(scenario(people, duration=30), seed=0) as sim:
        min_pair, max_spread = math.inf, 0.0
        for t in np.arange(1.0, 18.0, 0.5):
            sim.advance_to(t)
            pos = sim.people.pos
            d = np.linalg.norm(pos[:, None] - pos[None], axis=2)[np.triu_indices(3, 1)]
            min_pair = min(min_pair, d.min())
            max_spread = max(max_spread, np.ptp(pos[:, 0]))
        assert min_pair > 0.45  # no two bodies overlap
        # speeds differ by 25 %; without coherence the fastest would be > 3 m ahead by t = 18 s
        assert max_spread < 2.5


def test_people_give_way_to_the_robot():
    with Simulation(scenario(WALKER, robot="[5.0, 0.0, 0.0]"), seed=0) as sim:
        closest = math.inf
        for t in np.arange(0.5, 10.0, 0.25):
            sim.advance_to(t)
            closest = min(closest, float(np.linalg.norm(sim.people.pos[0] - [5.0, 0.0])))
        assert closest > 0.65
        assert not sim.metrics.collision_count


def test_driving_into_a_wall_is_blocked_and_is_a_collision():
    with Simulation(scenario(WALKER, robot="[0.0, -5.0, 0.0]"), seed=0) as sim:
        sim.robot.command(VelocityCommand(0.0, -1.0, 0.0), sim.t)
        for k in range(1, 30):
            sim.robot.command(VelocityCommand(0.0, -1.0, 0.0), sim.t)
            sim.advance_to(k * 0.1)
        assert "wall" in sim.metrics.collided_with
        assert sim.robot.y > -6.0 + 0.28  # the body never passes into the wall


def test_events_change_the_ground_truth_group_at_their_time():
    people = WALKER + "\n  - {id: 2, start: [0.0, 0.8], speed_mps: 1.2, path: [[5, 0.8], [8, 5]], group: companion}"
    extra = "events:\n  - {t_s: 6.0, person: 2, leaves: companion}"
    with Simulation(scenario(people, extra), seed=0) as sim:
        sim.advance_to(5.95)
        assert sim.companions() == {1, 2}
        sim.advance_to(6.0)
        assert sim.companions() == {1}
        assert sim.people.group_label[1] == -1  # and they stop cohering with the group


def test_same_seed_same_episode_and_seeds_differ():
    extra = "randomize: {position_m: 0.2, speed_frac: 0.1, start_delay_s: 0.5}"
    runs = []
    for seed in (4, 4, 5):
        with Simulation(scenario(WALKER, extra), seed=seed) as sim:
            sim.advance_to(6.0)
            runs.append((sim.people.pos.copy(), [t.x for t in sim.oracle_tracks()]))
    assert np.array_equal(runs[0][0], runs[1][0]) and runs[0][1] == runs[1][1]
    assert not np.array_equal(runs[0][0], runs[2][0])


def test_oracle_tracks_are_noisy_truth_with_history_in_odom():
    with Simulation(scenario(WALKER), seed=0, config=SimConfig(perception="oracle")) as sim:
        sim.advance_to(4.0)
        frame = sim.sensor_frame()
        assert frame.mode == "oracle" and frame.points is None
        (tr,) = frame.tracks
        assert tr.id == 1 and abs(tr.x - sim.people.pos[0, 0]) < 0.25
        assert tr.history.shape[1] == 3 and tr.history[-1, 0] == pytest.approx(4.0)
        assert tr.history[-1, 0] - tr.history[0, 0] == pytest.approx(3.2, abs=0.11)
        assert tr.vx == pytest.approx(sim.people.vel[0, 0], abs=0.25)
        assert frame.obstacles.shape[1] == 2 and len(frame.obstacles) > 100


def test_odometry_noise_drifts_odom_but_tracks_stay_consistent_with_it():
    sc = scenario(WALKER)
    sc = replace(sc, robot=replace(sc.robot, odom_noise=0.2))
    with Simulation(sc, seed=1) as sim:
        for k in range(1, 60):
            sim.robot.command(VelocityCommand(0.8, 0.0, 0.3), sim.t)
            sim.advance_to(k * 0.1)
        state = sim.robot_state()
        drift = math.hypot(state.x - sim.robot.x, state.y - sim.robot.y)
        assert drift > 0.01  # odom is no longer the world
        (tr,) = sim.oracle_tracks()
        # the person seen from the robot is where it truly is relative to the robot, in either frame
        true_rel = sim.people.pos[0] - [sim.robot.x, sim.robot.y]
        c, s = math.cos(sim.robot.yaw), math.sin(sim.robot.yaw)
        true_body = [c * true_rel[0] + s * true_rel[1], -s * true_rel[0] + c * true_rel[1]]
        odom_rel = np.array([tr.x - state.x, tr.y - state.y])
        c, s = math.cos(state.yaw), math.sin(state.yaw)
        odom_body = [c * odom_rel[0] + s * odom_rel[1], -s * odom_rel[0] + c * odom_rel[1]]
        assert np.allclose(true_body, odom_body, atol=0.25)


def test_bullet_bodies_have_each_persons_size():
    """Rays against Bullet's shapes: the head's top at the person's height, the arms' outer edge at the radius."""
    import pybullet as pb

    people = "\n".join([
        "  - {id: 1, start: [0.0, 0.0], speed_mps: 1.0, path: [[0.0, 0.0]], group: companion, height_m: 1.1}",
        "  - {id: 2, start: [0.0, 3.0], speed_mps: 1.0, path: [[0.0, 3.0]], height_m: 2.1, radius_m: 0.32}",
        "  - {id: 3, start: [8.0, 0.0], speed_mps: 1.0, path: [[8.0, 0.0]]}"])
    with Simulation(scenario(people), seed=0) as sim:
        pp = sim.people
        for i, pid in enumerate(sim.ids):
            x, y = pp.pos[i]
            c = sim.world.client
            down = pb.rayTest([x, y, 3.0], [x, y, 0.0], physicsClientId=c)[0]
            assert down[0] == sim.world.person_bodies[pid]
            assert down[3][2] == pytest.approx(pp.height_m[i], abs=2e-3)
            # across the body at the height of the hanging arms (their outer edge is the half-width)
            yaw = pp.yaw[i]
            side = np.array([-math.sin(yaw), math.cos(yaw)])
            z = 0.6 * pp.height_m[i]
            start = np.array([x, y]) + 1.5 * side
            hit = pb.rayTest([*start, z], [x, y, z], physicsClientId=c)[0]
            assert hit[0] == sim.world.person_bodies[pid]
            assert math.dist(hit[3][:2], (x, y)) == pytest.approx(pp.radius_m[i], abs=3e-3)
        assert pp.height_m.tolist() == [1.1, 2.1, 1.73]


def test_broad_people_keep_more_room_and_the_standard_body_walks_as_before():
    rows = [(0.8, 1.0), (0.0, 1.25), (-0.8, 1.1)]

    def spacing(extra: str) -> float:
        people = "\n".join(f"  - {{id: {i}, start: [0.0, {y}], speed_mps: {v}, path: [[25, {y}]], group: companion"
                           f"{extra}}}" for i, (y, v) in enumerate(rows, start=1))
        with Simulation(scenario(people, duration=30), seed=0) as sim:
            gaps = []
            for t in np.arange(2.0, 12.0, 0.5):
                sim.advance_to(t)
                pos = sim.people.pos
                gaps.append(np.linalg.norm(pos[:, None] - pos[None], axis=2)[np.triu_indices(3, 1)].min())
            return float(np.mean(gaps))

    standard, explicit, broad, slight = spacing(""), spacing(", radius_m: 0.225, height_m: 1.73"), \
        spacing(", radius_m: 0.4"), spacing(", radius_m: 0.12")
    assert explicit == standard  # the default body, given or not, to the bit
    assert slight < standard < broad
