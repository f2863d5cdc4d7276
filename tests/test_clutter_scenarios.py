"""The street scenarios of issue 15: person-sized clutter where the LiDAR sees it, a way through, people standing.

The scenario files are data; these tests check that each is what it was built to be: clutter
of every kind within the evaluation's 8 m of the companion group's path and never on it, a
standing group that stands, a crossing flow that crosses, and a robot that walks
street_clutter with the companion tree on LiDAR without touching anything.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from bt_companion.sim.scenario import BoxObstacle, CylinderObstacle, Scenario, load_scenario, scenario_names
from bt_companion.sim.simulation import SimConfig, Simulation

STREETS = ("street_clutter", "bus_stop_group")
RANGE_M = 8.0  # eval-perception's scoring range


def _path_samples(sc: Scenario, pid: int, step_m: float = 0.5) -> np.ndarray:
    """Points every ``step_m`` along person ``pid``'s nominal path, start included."""
    p = sc.person(pid)
    corners = [p.start] + [(w.x, w.y) for w in p.path]
    out = [np.array(corners[0], dtype=float)]
    for a, b in itertools.pairwise(corners):
        a, b = np.array(a, dtype=float), np.array(b, dtype=float)
        n = max(1, math.ceil(np.linalg.norm(b - a) / step_m))
        out += [a + (b - a) * k / n for k in range(1, n + 1)]
    return np.array(out)


def _companions(sc: Scenario) -> list[int]:
    return [p.id for p in sc.people if p.group == "companion"]


def _gap(xy: np.ndarray, ob) -> np.ndarray:
    """Distance from each point (N, 2) to the obstacle's outline (0 inside)."""
    d = xy - np.array(ob.center)
    if isinstance(ob, CylinderObstacle):
        return np.maximum(np.linalg.norm(d, axis=1) - ob.radius, 0.0)
    c, s = math.cos(ob.yaw), math.sin(ob.yaw)
    local = np.abs(np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1))
    return np.linalg.norm(np.maximum(local - 0.5 * np.array(ob.size), 0.0), axis=1)


def _kind(ob) -> str | None:
    """What a piece of street furniture is, by its size (the ranges issue 15's scenarios use)."""
    if isinstance(ob, BoxObstacle):
        return "bike stand" if min(ob.size) <= 0.1 and ob.height_m <= 1.0 else None
    r, h = ob.radius, ob.height_m
    if r <= 0.12 and h >= 4.0:
        return "lamp post"
    if r <= 0.06 and 2.2 <= h <= 2.8:
        return "sign pole"
    if 0.25 <= r <= 0.35 and 0.9 <= h <= 1.2:
        return "bin"
    if 0.08 <= r <= 0.12 and 0.8 <= h <= 1.0:
        return "bollard"
    return None


def test_the_new_scenarios_are_installed_and_load():
    names = scenario_names()
    for name in (*STREETS, "crossing_flow"):
        assert name in names
        sc = load_scenario(name)
        assert sc.name == name and len(_companions(sc)) == 3
        assert sc.randomize.body_height_m is not None and 0.0 < sc.randomize.lidar_dropout <= 0.1


@pytest.mark.parametrize("name", STREETS)
def test_clutter_of_every_kind_lies_within_lidar_range_of_the_groups_path(name):
    sc = load_scenario(name)
    path = np.concatenate([_path_samples(sc, pid) for pid in _companions(sc)])
    near = {}
    for ob in sc.obstacles:
        kind = _kind(ob)
        if kind is not None and (_gap(path, ob) <= RANGE_M).any():
            near.setdefault(kind, []).append(ob)
    assert set(near) == {"lamp post", "sign pole", "bin", "bollard", "bike stand"}
    bollards = sorted(ob.center[0] for ob in near["bollard"])
    assert len(bollards) >= 4 and min(np.diff(bollards)) == pytest.approx(1.5)  # a row, 1.5 m apart
    # most of the way, some clutter is in range: it cannot be passed by before the scoring starts
    clutter = [ob for obs in near.values() for ob in obs]
    for pid in _companions(sc):
        samples = _path_samples(sc, pid)
        nearest = np.min([_gap(samples, ob) for ob in clutter], axis=0)
        assert (nearest <= RANGE_M).mean() >= 0.9, pid


@pytest.mark.parametrize("name", STREETS)
def test_the_clutter_leaves_the_group_and_the_robot_a_way_through(name):
    sc = load_scenario(name)
    for pid in _companions(sc):
        samples = _path_samples(sc, pid, step_m=0.1)
        gap = min(float(_gap(samples, ob).min()) for ob in sc.obstacles)
        assert gap >= 1.0, (pid, gap)  # a body (0.23 m) and more than a robot's width between path and clutter
    # the robot walks beside the group's kerb-side member: the lane between it and the kerb stays open
    kerb_side = min(_companions(sc), key=lambda pid: sc.person(pid).start[1])
    lane = _path_samples(sc, kerb_side, step_m=0.1) + np.array([0.0, sc.robot.start[1] - sc.person(kerb_side).start[1]])
    assert min(float(_gap(lane, ob).min()) for ob in sc.obstacles) >= 0.8


def test_a_person_waits_among_the_poles_of_the_bus_stop():
    sc = load_scenario("street_clutter")
    waiting = [p for p in sc.people if p.group is None and len(p.path) == 1 and p.path[0].x == p.start[0]
               and p.path[0].y == p.start[1]]
    assert len(waiting) == 1
    start = np.array([waiting[0].start])
    poles = [ob for ob in sc.obstacles if _kind(ob) in ("sign pole", "lamp post") or
             (isinstance(ob, CylinderObstacle) and ob.radius <= 0.06)]
    assert sum(float(_gap(start, ob)[0]) <= 2.5 for ob in poles) >= 3


def test_the_bus_stop_group_stands_the_whole_episode_beside_the_companions_path():
    sc = load_scenario("bus_stop_group")
    waiting = [p.id for p in sc.people if p.group == "waiting"]
    assert len(waiting) == 3
    sizes = {p.id: p.height_m for p in sc.people}
    assert sizes[waiting[1]] is not None and sizes[waiting[1]] < 1.3  # a child among them
    with Simulation(sc, 0, SimConfig(perception="oracle")) as sim:
        idx = [sim.people.index[pid] for pid in waiting]
        first = sim.people.pos[idx].copy()
        for k in range(0, int(sc.duration_s * 2) + 1):
            sim.advance_to(0.5 * k)
            assert sim.people.present[idx].all()
            assert float(np.linalg.norm(sim.people.vel[idx], axis=1).max()) < 0.15, sim.t
        drift = np.linalg.norm(sim.people.pos[idx] - first, axis=1)
    assert drift.max() < 0.6
    path = np.concatenate([_path_samples(sc, pid) for pid in _companions(sc)])
    assert float(np.linalg.norm(path[:, None] - first[None], axis=2).min()) < 4.0  # walked past within 4 m
    pause = [w for w in sc.person(_companions(sc)[0]).path if w.wait_s > 0]
    assert pause and min(abs(pause[0].x - x) for x, _ in first) < 1.5  # and paused beside them


def test_the_crossing_flow_crosses_the_groups_way_from_both_sides():
    sc = load_scenario("crossing_flow")
    strangers = [p for p in sc.people if p.group != "companion"]
    sides = [math.copysign(1.0, p.start[1]) for p in strangers
             if p.start[1] * p.path[-1].y < 0]  # ends on the other side of the group's line y = 0
    assert len(sides) >= 6 and sides.count(1.0) >= 3 and sides.count(-1.0) >= 3
    with Simulation(sc, 0, SimConfig(perception="oracle")) as sim:
        crowd = []
        members = [sim.people.index[pid] for pid in _companions(sc)]
        others = [sim.people.index[p.id] for p in strangers]
        for k in range(int(sc.duration_s) + 1):
            sim.advance_to(float(k))
            centre = sim.people.pos[members].mean(axis=0)
            d = np.linalg.norm(sim.people.pos[others] - centre, axis=1)
            crowd.append(int((sim.people.present[others] & (d <= RANGE_M)).sum()))
    assert max(crowd) >= 4  # at the busiest second, four strangers or more within the scored range


@pytest.mark.slow
def test_the_companion_walks_street_clutter_on_lidar_without_touching_anything():
    from bt_companion.sim.runner import run_episode

    r = run_episode("street_clutter", "companion", 0, "lidar", duration_s=24.0)
    assert r["collision"] is False and r["success"] is True
    assert r["robot_distance_m"] > 20.0  # it walked the street, past the bollards and the bus stop
    assert r["min_person_distance_m"] > 0.45
