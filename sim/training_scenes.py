"""Random street scenes for training the learned people detector, and the scans they give.

Each seed makes one scene: a walled yard with the robot at a random pose, people of random
sizes (children included) alone, in pairs and in groups, walking or standing, some of
them among the clutter, and street clutter of person size and not (lamp posts, sign poles,
posts, bins, bollard rows, bike stands, boxes, benches, wall pieces, columns, ticket
machines). The scene is written as a scenario (the YAML format of ../shared/DESIGN.md) and
read back through ``sim.scenario.parse_scenario``, so it is validated as any scenario is,
and it is played by the real ``Simulation`` in LiDAR mode: the scans are the ones the
robot's detector gets, in odom, with the true positions of the people present.

Seeds start at ``MIN_SEED`` (1,000,000): every evaluation uses small seeds of its own
scenarios, so no training scene shares a seed with an evaluation episode, and the training
script keeps its validation seeds in a range of their own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from bt_companion.model import Pose2D, VelocityCommand
from bt_companion.perception.transform import sensor_to_odom
from bt_companion.sim.bodies import MAX_RADIUS_M, MIN_RADIUS_M, radius_for_height
from bt_companion.sim.lidar import LidarConfig
from bt_companion.sim.scenario import Scenario, parse_scenario
from bt_companion.sim.simulation import SimConfig, Simulation

MIN_SEED = 1_000_000
#: clutter kinds, each drawn by ``_clutter``; a scene draws from them uniformly
CLUTTER_KINDS = ("lamp_post", "sign_pole", "post", "bin", "bollards", "bike_stand", "box", "bench", "wall",
                 "column", "ticket_machine")


@dataclass(frozen=True)
class SceneScan:
    """One harvested scan: the cloud in odom (z above ground), the sensor, and the truth.

    ``people_xy`` (M, 2) are the body centres of the people present, in odom, and
    ``people_height_m`` their heights.
    """

    seed: int
    t: float
    points: np.ndarray
    sensor: Pose2D
    sensor_z_m: float
    people_xy: np.ndarray
    people_height_m: np.ndarray


@dataclass
class _Layout:
    """What is placed so far, to keep new things clear of it."""

    rng: np.random.Generator
    half: float
    circles: list[tuple[float, float, float]]  # x, y, radius of every obstacle footprint's bounding circle

    def free(self, x: float, y: float, clearance: float) -> bool:
        inside = abs(x) <= self.half - clearance - 0.3 and abs(y) <= self.half - clearance - 0.3
        return inside and all(math.hypot(x - cx, y - cy) >= r + clearance for cx, cy, r in self.circles)


def _cylinder(x: float, y: float, r: float, h: float) -> dict[str, Any]:
    return {"cylinder": {"center": [round(x, 3), round(y, 3)], "radius": round(r, 3), "height_m": round(h, 3)}}


def _box(x: float, y: float, sx: float, sy: float, yaw: float, h: float) -> dict[str, Any]:
    return {"box": {"center": [round(x, 3), round(y, 3)], "size": [round(sx, 3), round(sy, 3)],
                    "yaw": round(yaw, 4), "height_m": round(h, 3)}}


def _clutter(kind: str, x: float, y: float, rng: np.random.Generator) -> list[tuple[dict[str, Any], float, float,
                                                                                   float]]:
    """The obstacles of one clutter item at (x, y): (obstacle, centre x, centre y, bounding radius)."""
    u = rng.uniform
    yaw = u(-math.pi, math.pi)
    c, s = math.cos(yaw), math.sin(yaw)
    out: list[tuple[dict[str, Any], float, float, float]] = []
    if kind in ("lamp_post", "sign_pole", "post", "bin", "column"):
        r, h = {
            "lamp_post": (u(0.06, 0.15), u(3.0, 6.0)),
            "sign_pole": (u(0.03, 0.06), u(2.0, 3.0)),
            "post": (u(0.04, 0.12), u(0.9, 2.2)),
            "bin": (u(0.18, 0.35), u(0.6, 1.2)),
            "column": (u(0.15, 0.4), u(1.3, 3.0)),
        }[kind]
        out.append((_cylinder(x, y, r, h), x, y, r))
    elif kind == "bollards":
        n, gap, r, h = int(rng.integers(3, 7)), u(1.0, 1.8), u(0.06, 0.12), u(0.6, 1.1)
        for k in range(n):
            d = (k - 0.5 * (n - 1)) * gap
            out.append((_cylinder(x + c * d, y + s * d, r, h), x + c * d, y + s * d, r))
    elif kind == "bike_stand":
        n, gap, length, h = int(rng.integers(2, 6)), u(0.6, 0.9), u(0.5, 0.8), u(0.7, 0.9)
        for k in range(n):
            d = (k - 0.5 * (n - 1)) * gap
            out.append((_box(x + c * d, y + s * d, 0.05, length, yaw, h), x + c * d, y + s * d, 0.5 * length))
    elif kind == "box":
        sx, sy, h = u(0.3, 1.2), u(0.3, 1.2), u(0.4, 1.9)
        out.append((_box(x, y, sx, sy, yaw, h), x, y, 0.5 * math.hypot(sx, sy)))
    elif kind == "bench":
        sx, sy, h = u(1.2, 2.0), u(0.4, 0.6), u(0.45, 0.9)
        out.append((_box(x, y, sx, sy, yaw, h), x, y, 0.5 * math.hypot(sx, sy)))
    elif kind == "wall":
        sx, sy, h = u(1.5, 5.0), u(0.15, 0.3), u(0.8, 2.6)
        out.append((_box(x, y, sx, sy, yaw, h), x, y, 0.5 * math.hypot(sx, sy)))
    elif kind == "ticket_machine":
        sx, sy, h = u(0.3, 0.5), u(0.2, 0.4), u(1.0, 2.0)
        out.append((_box(x, y, sx, sy, yaw, h), x, y, 0.5 * math.hypot(sx, sy)))
    else:
        raise ValueError(f"unknown clutter kind {kind!r}")
    return out


def _formation(size: int, walking: bool, heading: float, spacing: float,
               rng: np.random.Generator) -> list[tuple[float, float]]:
    """Offsets of a unit's members from its centre: abreast, in file or in two rows when walking; a circle standing."""
    if size == 1:
        return [(0.0, 0.0)]
    if not walking:
        rad = spacing * size / (2 * math.pi) * 1.6
        return [(rad * math.cos(2 * math.pi * k / size), rad * math.sin(2 * math.pi * k / size)) for k in range(size)]
    shape = rng.uniform()
    if shape < 0.5:  # abreast: (along, across) = (0, k)
        local = [(0.0, (k - 0.5 * (size - 1)) * spacing) for k in range(size)]
    elif shape < 0.75:  # in file, one behind the other
        gap = float(rng.uniform(0.8, 1.4))
        local = [((k - 0.5 * (size - 1)) * gap, 0.0) for k in range(size)]
    else:  # two rows, staggered a little
        gap = float(rng.uniform(0.9, 1.3))
        per_row = (size + 1) // 2
        local = [((r - 0.5) * gap, (c - 0.5 * (per_row - 1)) * spacing + 0.15 * r)
                 for k in range(size) for r, c in [divmod(k, per_row)]]
    ch, sh = math.cos(heading), math.sin(heading)
    return [(ch * a - sh * b, sh * a + ch * b) for a, b in local]


def scene_dict(seed: int) -> dict[str, Any]:
    """The scenario (as a mapping in the scenario YAML format) that ``seed`` makes."""
    if seed < MIN_SEED:
        raise ValueError(f"training scene seeds start at {MIN_SEED:,} (evaluations own the small seeds), got {seed}")
    rng = np.random.default_rng([seed, 0x7E57])
    half = float(rng.uniform(8.0, 14.0))
    lay = _Layout(rng, half, [])
    rx, ry = rng.uniform(-0.4 * half, 0.4 * half, size=2)
    ryaw = float(rng.uniform(-math.pi, math.pi))
    lay.circles.append((float(rx), float(ry), 0.6))  # the robot's footprint, kept clear of everything

    def around(lo: float, hi: float) -> tuple[float, float]:
        a, d = rng.uniform(-math.pi, math.pi), math.sqrt(rng.uniform(lo * lo, hi * hi))  # uniform over the ring
        return float(rx + d * math.cos(a)), float(ry + d * math.sin(a))

    obstacles: list[dict[str, Any]] = []
    anchors: list[tuple[float, float]] = []  # clutter a person may stand among
    for _ in range(int(rng.integers(2, 14))):
        kind = CLUTTER_KINDS[int(rng.integers(len(CLUTTER_KINDS)))]
        for _try in range(10):
            x, y = around(1.2, 11.0)
            parts = _clutter(kind, x, y, rng)
            if all(lay.free(px, py, pr + 0.3) for _, px, py, pr in parts):
                for ob, px, py, pr in parts:
                    obstacles.append(ob)
                    lay.circles.append((px, py, pr))
                    anchors.append((px, py))
                break
    lay.circles[0] = (float(rx), float(ry), 1.0)  # people start at least 1 m from the robot

    people: list[dict[str, Any]] = []
    for unit in range(int(rng.integers(1, 8))):
        draw = rng.uniform()  # alone, a pair, a group, a crowd's wave
        size = 1 if draw < 0.4 else 2 if draw < 0.65 else int(rng.integers(3, 6)) if draw < 0.9 else \
            int(rng.integers(6, 9))
        walking = rng.uniform() < 0.55
        heading = float(rng.uniform(-math.pi, math.pi))
        spacing = float(rng.uniform(0.5, 1.0))
        for _try in range(10):
            if anchors and rng.uniform() < 0.3:  # among the clutter: a bus stop, a bike stand
                ax, ay = anchors[int(rng.integers(len(anchors)))]
                a = rng.uniform(-math.pi, math.pi)
                cx, cy = ax + 0.7 * math.cos(a), ay + 0.7 * math.sin(a)
            else:
                cx, cy = around(0.8, 11.0)
            offs = _formation(size, walking, heading, spacing, rng)
            starts = [(cx + ox, cy + oy) for ox, oy in offs]
            if all(lay.free(x, y, 0.35) for x, y in starts):
                break
        else:
            continue
        speed = float(rng.uniform(0.4, 1.6))
        run = float(rng.uniform(3.0, 10.0))
        dest = (cx + run * math.cos(heading), cy + run * math.sin(heading))
        for k, (x, y) in enumerate(starts):
            lay.circles.append((x, y, 0.3))
            goal = (dest[0] + offs[k][0], dest[1] + offs[k][1])
            if walking and lay.free(goal[0], goal[1], 0.35):
                path: list[Any] = [[round(goal[0], 3), round(goal[1], 3)]]
            else:
                path = [{"to": [round(x, 3), round(y, 3)], "wait_s": 60}]
            height, radius = _body_size(rng)
            person: dict[str, Any] = {"id": len(people) + 1, "start": [round(x, 3), round(y, 3)],
                                      "speed_mps": round(speed * float(rng.uniform(0.95, 1.05)), 3), "path": path,
                                      "height_m": height, "radius_m": radius}
            if unit == 0:
                person["group"] = "companion"
            people.append(person)
    if not people:  # the scenario format needs someone to accompany
        x, y = around(1.5, 6.0)
        height, radius = _body_size(rng)
        people.append({"id": 1, "start": [round(x, 3), round(y, 3)], "speed_mps": 1.0,
                       "path": [{"to": [round(x, 3), round(y, 3)], "wait_s": 60}], "group": "companion",
                       "height_m": height, "radius_m": radius})
    elif not any("group" in p for p in people):
        people[0]["group"] = "companion"
    return {
        "format": "bt_companion.scenario/1",
        "name": f"training_{seed}",
        "description": "a random street scene for training the learned people detector (sim/training_scenes.py)",
        "duration_s": 30,
        "world": {"bounds_m": {"x": [round(-half, 3), round(half, 3)], "y": [round(-half, 3), round(half, 3)]},
                  "wall_height_m": round(float(rng.uniform(1.0, 3.0)), 3)},
        "robot": {"start": [round(float(rx), 3), round(float(ry), 3), round(ryaw, 4)]},
        "people": people,
        "obstacles": obstacles,
        "randomize": {"start_delay_s": 0.5, "lidar_dropout": round(float(rng.uniform(0.0, 0.15)), 4)},
    }


def _body_size(rng: np.random.Generator) -> tuple[float, float]:
    """A person's height and shoulder half-width: a child a quarter of the time (1.0-1.45 m), else 1.5-2.1 m.

    The width is the body model's proportion for that height, varied by +-15 % (slim and broad).
    """
    height = float(rng.uniform(1.0, 1.45) if rng.uniform() < 0.25 else rng.uniform(1.5, 2.1))
    radius = float(np.clip(radius_for_height(height) * rng.uniform(0.85, 1.15), MIN_RADIUS_M, MAX_RADIUS_M))
    return round(height, 3), round(radius, 3)


def scene(seed: int) -> Scenario:
    """The validated scenario of ``seed`` (through the scenario reader, as any scenario file)."""
    text = yaml.safe_dump(scene_dict(seed), sort_keys=False, default_flow_style=None)
    return parse_scenario(text, f"<training scene {seed}>")


def harvest(seed: int, scans: int = 6, every_s: float = 0.5, start_s: float = 0.5,
            lidar_points: int = 20000) -> list[SceneScan]:
    """Play the scene of ``seed`` in LiDAR mode and keep ``scans`` scans, ``every_s`` apart from ``start_s``.

    The robot drives at a random constant velocity (a third of the scenes it stands), so the
    sensor sees the scene from several poses; clouds are moved to odom with the robot pose
    of their frame, as the perception pipeline does. The LiDAR runs at ``1 / every_s`` Hz, so
    no scan is cast that is not kept (the sensor's pattern still turns from scan to scan).
    """
    if not every_s > 0 or scans < 1:
        raise ValueError(f"harvest needs every_s > 0 and scans >= 1, got {every_s}, {scans}")
    sc = scene(seed)
    rng = np.random.default_rng([seed, 0xD21E])
    still = rng.uniform() < 0.33
    cmd = VelocityCommand() if still else VelocityCommand(vx=float(rng.uniform(0.0, 0.8)),
                                                          wz=float(rng.uniform(-0.3, 0.3)))
    out: list[SceneScan] = []
    config = SimConfig(perception="lidar", lidar=LidarConfig(points=lidar_points, rate_hz=1.0 / every_s))
    first = math.ceil(start_s / every_s - 1e-9)
    with Simulation(sc, seed, config) as sim:
        for k in range(first, first + scans):
            t = k * every_s
            while sim.t < t - 1e-9:  # the base forgets a command after 0.5 s: renew it every 0.25 s
                sim.robot.command(cmd, sim.t)
                sim.advance_to(min(t, sim.t + 0.25))
            frame = sim.sensor_frame()
            if frame.points is None or frame.points_t is None:
                continue
            odom, sensor = sensor_to_odom(frame.points, frame.robot, frame.extrinsic)
            rot, trans = sim.robot.world_to_odom()
            present = np.flatnonzero(sim.people.present)
            out.append(SceneScan(
                seed=seed, t=float(frame.points_t), points=odom, sensor=sensor, sensor_z_m=float(frame.extrinsic.z),
                people_xy=sim.people.pos[present] @ rot.T + trans,
                people_height_m=np.asarray(sim.people.height_m, dtype=float)[present],
            ))
    return out


__all__ = ["CLUTTER_KINDS", "MIN_SEED", "SceneScan", "harvest", "scene", "scene_dict"]
