"""The pybullet world: walls at the scenario's bounds, obstacles, the robot's body and people's bodies.

Everything here is kinematic. pybullet is used for what it does well and fast in C: casting
LiDAR rays against real 3D shapes and testing contacts between convex shapes. Motion (the
robot's base, people's social force) is integrated in numpy and written to the bodies with
``resetBasePositionAndOrientation``; no dynamics are simulated, so no solver time is spent and
a step costs microseconds. The ground is the plane z = 0; the LiDAR intersects it analytically.

Alongside the bodies the world keeps a 2D description of the static geometry (wall and box
edges as segments, cylinders as circles) for the social-force model and the ground-truth
obstacle points of the oracle perception mode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pybullet as pb

from bt_companion.sim.bodies import BodyParts, body_parts, resolve_size
from bt_companion.sim.scenario import BoxObstacle, CylinderObstacle, Scenario

# An AgileX Scout Mini is about 0.61 m long, 0.58 m wide and 0.25 m tall (without payload).
ROBOT_LENGTH_M = 0.61
ROBOT_WIDTH_M = 0.58
ROBOT_HEIGHT_M = 0.30
ROBOT_CLEARANCE_M = 0.02
ROBOT_RADIUS_M = 0.5 * math.hypot(ROBOT_LENGTH_M, ROBOT_WIDTH_M)  # bounding circle, 0.42 m

# People: bodies of their own size (scenario ``height_m``/``radius_m``), made of capsules and a
# head sphere: legs, two torso halves (a rounded oblong cross-section), shoulders, arms
# (sim/bodies.py). Primitives, not a convex hull: pybullet's ray test against a 96-vertex hull
# costs ~6.5 us a ray, against these ~3.5 us. Bullet's shapes are fixed, so they have the rest
# pose (standing, arms down); the closed-form LiDAR caster swings the limbs of walking people.
_PARK_Z = -50.0  # where absent people wait, below the ground, out of every ray's way


def _quat_yaw(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))


def _quat_z_to(d: np.ndarray) -> list[float]:
    """The rotation (x, y, z, w) that turns the z axis (a Bullet capsule's) onto the unit vector d."""
    axis = np.array([-d[1], d[0], 0.0])  # z x d
    sin_a, cos_a = float(np.linalg.norm(axis)), float(d[2])
    if sin_a < 1e-12:
        return [0.0, 0.0, 0.0, 1.0] if cos_a > 0 else [1.0, 0.0, 0.0, 0.0]
    half = 0.5 * math.atan2(sin_a, cos_a)
    axis = axis / sin_a * math.sin(half)
    return [float(axis[0]), float(axis[1]), float(axis[2]), math.cos(half)]


def person_shape_args(parts: BodyParts, i: int) -> dict[str, list]:
    """``createCollisionShapeArray`` arguments for body i of ``parts``: a capsule per part (a sphere for the head)."""
    types, radii, lengths, positions, orientations = [], [], [], [], []
    for k in range(parts.radius.shape[1]):
        a = np.array([parts.ax[i, k], parts.ay[i, k], parts.az[i, k]])
        b = np.array([parts.bx[i, k], parts.by[i, k], parts.bz[i, k]])
        length = float(np.linalg.norm(b - a))
        types.append(pb.GEOM_CAPSULE if length > 0 else pb.GEOM_SPHERE)
        radii.append(float(parts.radius[i, k]))
        lengths.append(length)
        positions.append([float(v) for v in 0.5 * (a + b)])
        orientations.append(_quat_z_to((b - a) / length) if length > 0 else [0.0, 0.0, 0.0, 1.0])
    return {"shapeTypes": types, "radii": radii, "lengths": lengths, "collisionFramePositions": positions,
            "collisionFrameOrientations": orientations}


@dataclass(frozen=True)
class StaticGeometry:
    """2D static geometry: segments (S, 4) as x0 y0 x1 y1, circles (C, 3) as x y r, and bounding info."""

    segments: np.ndarray
    circles: np.ndarray
    # For LiDAR culling: bounding circles (B, 3) x y rho and top heights (B,) of the obstacles.
    obstacle_circles: np.ndarray
    obstacle_tops: np.ndarray
    bounds: tuple[float, float, float, float]
    wall_height_m: float
    # For the LiDAR's exact per-obstacle culling: each obstacle's footprint (B, 3) as half length,
    # half width and yaw of a box, NaN for a cylinder (its bounding circle is its footprint).
    # Empty when unknown (geometry built by hand): the bounding circles alone are used.
    obstacle_boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def outline_points(self, spacing_m: float = 0.1) -> np.ndarray:
        """Points every ``spacing_m`` along all walls, box edges and cylinder rims, (K, 2) in world."""
        pts: list[np.ndarray] = []
        for x0, y0, x1, y1 in self.segments:
            n = max(2, int(math.ceil(math.hypot(x1 - x0, y1 - y0) / spacing_m)) + 1)
            s = np.linspace(0.0, 1.0, n)
            pts.append(np.stack([x0 + s * (x1 - x0), y0 + s * (y1 - y0)], axis=1))
        for cx, cy, r in self.circles:
            n = max(8, int(math.ceil(2 * math.pi * r / spacing_m)))
            a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
            pts.append(np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1))
        return np.concatenate(pts, axis=0) if pts else np.zeros((0, 2))


def box_corners(ob: BoxObstacle) -> np.ndarray:
    """The four footprint corners of a box obstacle, counter-clockwise, (4, 2)."""
    c, s = math.cos(ob.yaw), math.sin(ob.yaw)
    hx, hy = 0.5 * ob.size[0], 0.5 * ob.size[1]
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    rot = np.array([[c, -s], [s, c]])
    return local @ rot.T + np.asarray(ob.center)


def static_geometry(scenario: Scenario) -> StaticGeometry:
    """2D geometry of the walls and obstacles of a scenario."""
    x0, x1, y0, y1 = scenario.bounds
    segs = [[x0, y0, x1, y0], [x1, y0, x1, y1], [x1, y1, x0, y1], [x0, y1, x0, y0]]
    circles = []
    ob_circles, ob_tops, ob_boxes = [], [], []
    for ob in scenario.obstacles:
        if isinstance(ob, BoxObstacle):
            cs = box_corners(ob)
            for i in range(4):
                a, b = cs[i], cs[(i + 1) % 4]
                segs.append([a[0], a[1], b[0], b[1]])
            ob_circles.append([ob.center[0], ob.center[1], 0.5 * math.hypot(*ob.size)])
            ob_boxes.append([0.5 * ob.size[0], 0.5 * ob.size[1], ob.yaw])
        else:
            circles.append([ob.center[0], ob.center[1], ob.radius])
            ob_circles.append([ob.center[0], ob.center[1], ob.radius])
            ob_boxes.append([math.nan, math.nan, math.nan])
        ob_tops.append(ob.height_m)
    return StaticGeometry(
        segments=np.asarray(segs, dtype=float).reshape(-1, 4),
        circles=np.asarray(circles, dtype=float).reshape(-1, 3),
        obstacle_circles=np.asarray(ob_circles, dtype=float).reshape(-1, 3),
        obstacle_tops=np.asarray(ob_tops, dtype=float),
        obstacle_boxes=np.asarray(ob_boxes, dtype=float).reshape(-1, 3),
        bounds=scenario.bounds,
        wall_height_m=scenario.wall_height_m,
    )


class World:
    """The pybullet client with the bodies of one scenario; close() it when done."""

    def __init__(self, scenario: Scenario, person_ids: list[int], gui: bool = False) -> None:
        self.client = pb.connect(pb.GUI if gui else pb.DIRECT)
        self.geometry = static_geometry(scenario)
        c = self.client
        plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
        self.ground = pb.createMultiBody(0, plane, physicsClientId=c)

        x0, x1, y0, y1 = scenario.bounds
        h, t = scenario.wall_height_m, 0.2
        self.static_bodies: list[int] = []
        for cx, cy, sx, sy in (
            (0.5 * (x0 + x1), y0 - 0.5 * t, x1 - x0 + 2 * t, t),
            (0.5 * (x0 + x1), y1 + 0.5 * t, x1 - x0 + 2 * t, t),
            (x0 - 0.5 * t, 0.5 * (y0 + y1), t, y1 - y0),
            (x1 + 0.5 * t, 0.5 * (y0 + y1), t, y1 - y0),
        ):
            self.static_bodies.append(self._box(cx, cy, sx, sy, h, 0.0))
        self.obstacle_bodies: list[int] = []
        for ob in scenario.obstacles:
            if isinstance(ob, BoxObstacle):
                body = self._box(ob.center[0], ob.center[1], ob.size[0], ob.size[1], ob.height_m, ob.yaw)
            else:
                assert isinstance(ob, CylinderObstacle)
                shape = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=ob.radius, height=ob.height_m,
                                                physicsClientId=c)
                body = pb.createMultiBody(0, shape, basePosition=[ob.center[0], ob.center[1], 0.5 * ob.height_m],
                                          physicsClientId=c)
            self.obstacle_bodies.append(body)
        self.static_bodies.extend(self.obstacle_bodies)

        robot_shape = pb.createCollisionShape(
            pb.GEOM_BOX, halfExtents=[0.5 * ROBOT_LENGTH_M, 0.5 * ROBOT_WIDTH_M, 0.5 * ROBOT_HEIGHT_M],
            physicsClientId=c)
        self.robot_body = pb.createMultiBody(0, robot_shape, physicsClientId=c)
        self.robot_pose = (0.0, 0.0, 0.0)  # as set_robot_pose last placed the body

        # each person's shape at their size, in the rest pose; one shape per distinct size
        specs = {p.id: p for p in scenario.people}
        sizes = [resolve_size(specs[pid].height_m, specs[pid].radius_m) if pid in specs else resolve_size(None, None)
                 for pid in person_ids]
        n = len(sizes)
        rest = body_parts(np.array([h for h, _ in sizes]).reshape(n), np.array([r for _, r in sizes]).reshape(n),
                          np.zeros(n), np.zeros(n))
        shapes: dict[tuple[float, float], int] = {}
        self.person_bodies: dict[int, int] = {}
        for i, pid in enumerate(person_ids):
            if sizes[i] not in shapes:
                shapes[sizes[i]] = pb.createCollisionShapeArray(**person_shape_args(rest, i), physicsClientId=c)
            self.person_bodies[pid] = pb.createMultiBody(0, shapes[sizes[i]], basePosition=[0, 0, _PARK_Z],
                                                         physicsClientId=c)
        self._parked: dict[int, bool] = dict.fromkeys(person_ids, True)
        self.body_names: dict[int, str] = {b: "wall" for b in self.static_bodies[:4]}
        self.body_names.update({b: f"obstacle{i}" for i, b in enumerate(self.obstacle_bodies)})
        self.body_names.update({b: f"person{pid}" for pid, b in self.person_bodies.items()})
        self.body_names[self.robot_body] = "robot"

    def _box(self, cx: float, cy: float, sx: float, sy: float, h: float, yaw: float) -> int:
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[0.5 * sx, 0.5 * sy, 0.5 * h],
                                        physicsClientId=self.client)
        return pb.createMultiBody(0, shape, basePosition=[cx, cy, 0.5 * h], baseOrientation=_quat_yaw(yaw),
                                  physicsClientId=self.client)

    def set_robot_pose(self, x: float, y: float, yaw: float) -> None:
        self.robot_pose = (x, y, yaw)  # where the robot's body is, for the LiDAR's culling
        pb.resetBasePositionAndOrientation(self.robot_body, [x, y, ROBOT_CLEARANCE_M + 0.5 * ROBOT_HEIGHT_M],
                                           _quat_yaw(yaw), physicsClientId=self.client)

    def set_person(self, pid: int, x: float, y: float, yaw: float, present: bool) -> None:
        """Place a person's body; absent people are parked below the ground."""
        body = self.person_bodies[pid]
        if present:
            pb.resetBasePositionAndOrientation(body, [x, y, 0.0], _quat_yaw(yaw), physicsClientId=self.client)
            self._parked[pid] = False
        elif not self._parked[pid]:
            pb.resetBasePositionAndOrientation(body, [0.0, 0.0, _PARK_Z], _quat_yaw(0.0), physicsClientId=self.client)
            self._parked[pid] = True

    def robot_contacts(self, bodies: list[int], margin: float = 0.0) -> list[int]:
        """Which of ``bodies`` touch the robot's body (exact convex tests by pybullet)."""
        hits = []
        for b in bodies:
            if pb.getClosestPoints(self.robot_body, b, margin, physicsClientId=self.client):
                hits.append(b)
        return hits

    def close(self) -> None:
        if self.client is not None and pb.isConnected(self.client):
            pb.disconnect(self.client)
        self.client = None
