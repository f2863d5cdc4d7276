"""The simulated MID-360: points on people, none inside the robot, exact culling, noise, limits."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from bt_companion.sim.lidar import Lidar, LidarConfig
from bt_companion.sim.scenario import parse_scenario
from bt_companion.sim.simulation import SimConfig, Simulation
from bt_companion.sim.world import ROBOT_LENGTH_M, ROBOT_WIDTH_M

SCENE = """\
format: bt_companion.scenario/1
name: lidar
duration_s: 10
world: {bounds_m: {x: [-10, 20], y: [-8, 8]}}
robot: {start: [0.0, 0.0, 0.3]}
people:
  - {id: 1, start: [3.0, 0.0], speed_mps: 1.0, path: [[3.0, 0.0]], group: companion}
  - {id: 2, start: [-2.0, 4.0], speed_mps: 1.0, path: [[-2.0, 4.0]]}
obstacles:
  - {box: {center: [6, -4.0], size: [2, 1], yaw: 0.4}}
  - {cylinder: {center: [-4, -3], radius: 0.3}}
"""


# bodies of different sizes, standing (Bullet's shapes have the rest pose): a child, a tall broad
# adult, a slight one beside the pillar
SIZED_SCENE = SCENE.replace(
    "path: [[3.0, 0.0]], group: companion}", "path: [[3.0, 0.0]], group: companion, height_m: 1.1}").replace(
    "path: [[-2.0, 4.0]]}", "path: [[-2.0, 4.0]], height_m: 2.05, radius_m: 0.3}\n"
    "  - {id: 3, start: [-3.2, -2.0], speed_mps: 1.0, path: [[-3.2, -2.0]], height_m: 1.6, radius_m: 0.17}")


def _make_sim(text: str) -> Simulation:
    return Simulation(parse_scenario(text, "lidar.yaml"), seed=0,
                      config=SimConfig(perception="lidar", lidar=LidarConfig(points=20000)))


@pytest.fixture
def sim():
    s = _make_sim(SCENE)
    yield s
    s.close()


@pytest.fixture(params=["standard", "sized"])
def any_sim(request):
    """The scene with standard bodies, and with bodies of several sizes."""
    s = _make_sim(SCENE if request.param == "standard" else SIZED_SCENE)
    yield s
    s.close()


def _to_world(sim: Simulation, pts: np.ndarray) -> np.ndarray:
    yaw = sim.robot.yaw
    c, s = math.cos(yaw), math.sin(yaw)
    return np.stack([sim.robot.x + c * pts[:, 0] - s * pts[:, 1], sim.robot.y + s * pts[:, 0] + c * pts[:, 1],
                     0.4 + pts[:, 2]], axis=1)


def test_scan_of_a_person_3m_away_has_points_on_the_body_and_none_inside_the_robot(sim):
    frame = sim.sensor_frame()
    assert frame.mode == "lidar" and frame.tracks is None
    pts = frame.points
    assert pts.dtype == np.float32 and pts.shape[1] == 3
    world = _to_world(sim, pts.astype(float))
    person = sim.world.person_bodies[1]
    on_body = world[sim.lidar.last_bodies == person]
    assert len(on_body) > 30
    # those points lie on a 0.45 m wide, 1.73 m tall body standing at (3, 0)
    assert np.all(np.abs(on_body[:, 0] - 3.0) < 0.3) and np.all(np.abs(on_body[:, 1]) < 0.3)
    assert on_body[:, 2].min() < 0.5 and on_body[:, 2].max() > 1.3
    # none inside the robot's footprint (in the base frame)
    c, s = math.cos(-sim.robot.yaw), math.sin(-sim.robot.yaw)
    rel = world[:, :2] - [sim.robot.x, sim.robot.y]
    local = rel @ np.array([[c, -s], [s, c]]).T
    inside = (np.abs(local[:, 0]) < 0.5 * ROBOT_LENGTH_M) & (np.abs(local[:, 1]) < 0.5 * ROBOT_WIDTH_M)
    assert not inside.any()


def test_culled_scan_equals_casting_every_ray(sim):
    pp = sim.people
    for k in range(3):
        full = Lidar(sim.world, replace(sim.lidar.config, caster="bullet", cull=False), np.random.default_rng(k))
        cull = Lidar(sim.world, replace(sim.lidar.config, caster="bullet", cull=True), np.random.default_rng(k))
        args = (sim.robot.x, sim.robot.y, 0.4, sim.robot.yaw, k, pp.pos[pp.present])
        a, b = full.scan(*args), cull.scan(*args)
        # the same returns from the same bodies; ranges agree to Bullet's convex-cast tolerance (rays differ in length)
        assert a.shape == b.shape and np.allclose(a, b, atol=1e-3)
        assert np.array_equal(full.last_bodies, cull.last_bodies)
        assert cull.last_cast < 0.5 * full.last_cast


def test_ranges_fov_and_noise(sim):
    pts = sim.sensor_frame().points.astype(float)
    r = np.linalg.norm(pts, axis=1)
    el = np.degrees(np.arcsin(pts[:, 2] / r))
    assert r.min() >= 0.1 and r.max() <= 40.0
    assert el.min() >= -7.5 and el.max() <= 52.5
    assert len(pts) <= 20000
    ground = sim.lidar.last_bodies == -1
    # ground returns: the true range is 0.4 / sin(-el); the residual is the 2 cm range noise
    true_r = 0.4 / np.sin(np.radians(-el[ground]))
    residual = r[ground] - true_r
    assert 0.012 < residual.std() < 0.03


def test_point_count_and_scan_rate():
    s = Simulation(parse_scenario(SCENE, "lidar.yaml"), seed=0,
                   config=SimConfig(perception="lidar", lidar=LidarConfig(points=8000)))
    try:
        first = s.sensor_frame().points_t
        s.advance_to(0.55)
        frame = s.sensor_frame()
        assert first == 0.0 and frame.points_t == pytest.approx(0.5)
        assert s.scan_count == 6 and len(frame.points) < 8000
    finally:
        s.close()


@pytest.mark.parametrize("sensor_z", [0.4, 0.25])  # 0.25: a mount inside the robot's body, whose rays can hit it
def test_exact_culling_of_body_parts_changes_no_point(any_sim, sensor_z):
    """Step 4 (people's parts, obstacles' real shapes, the robot) casts fewer rays, the same cloud to the bit."""
    sim = any_sim
    pp = sim.people
    cast_cyl = cast_exact = 0
    # beside the person, near the box and the pillar, by a wall, in the open; facing all ways
    for k, (x, y, yaw) in enumerate([(0.0, 0.0, 0.3), (2.2, 0.4, 2.5), (5.0, -3.0, -0.7), (-3.2, -2.4, 1.9),
                                     (-9.2, 7.1, 0.0), (2.6, -0.1, 3.1)]):
        cyl = Lidar(sim.world, replace(sim.lidar.config, caster="bullet"), np.random.default_rng(k))
        exact = Lidar(sim.world, replace(sim.lidar.config, caster="bullet"), np.random.default_rng(k))
        sim.world.set_robot_pose(x, y, yaw)
        present = np.nonzero(pp.present)[0]
        args = (x, y, sensor_z, yaw, k, pp.pos[present])
        bodies = pp.bodies(present)
        a, b = cyl.scan(*args, bodies=bodies), exact.scan(*args, pp.yaw[present], bodies=bodies)
        assert a.shape == b.shape and np.array_equal(a, b)
        assert np.array_equal(cyl.last_bodies, exact.last_bodies)
        cast_cyl += cyl.last_cast
        cast_exact += exact.last_cast
    # from inside the robot's body every ray might hit it: nothing may be dropped then
    assert cast_exact < 0.9 * cast_cyl if sensor_z > 0.4 - 1e-9 else cast_exact <= cast_cyl


def _surface_gap(sim: Simulation, point: np.ndarray, body: int) -> float:
    """How far a world point lies from the exact surface of a body (a person, an obstacle, a wall)."""
    world, pp = sim.world, sim.people
    names = world.body_names
    name = names[body]
    if name.startswith("person"):  # Bullet's body: the person's parts at rest
        i = sim.ids.index(int(name[len("person"):]))
        parts = pp.bodies([i]).at_rest().parts()
        c, s = math.cos(pp.yaw[i]), math.sin(pp.yaw[i])
        px, py = pp.pos[i]
        gaps = []
        for k in range(parts.radius.shape[1]):
            a = np.array([px + c * parts.ax[0, k] - s * parts.ay[0, k], py + s * parts.ax[0, k] + c * parts.ay[0, k],
                          parts.az[0, k]])
            b = np.array([px + c * parts.bx[0, k] - s * parts.by[0, k], py + s * parts.bx[0, k] + c * parts.by[0, k],
                          parts.bz[0, k]])
            e = b - a
            t = 0.0 if not e.any() else float(np.clip((point - a) @ e / (e @ e), 0.0, 1.0))
            gaps.append(abs(float(np.linalg.norm(point - a - t * e)) - float(parts.radius[0, k])))
        return min(gaps)
    if name.startswith("obstacle"):
        ob = sim.scenario.obstacles[int(name[len("obstacle"):])]
        if hasattr(ob, "radius"):  # an upright cylinder: distance to its side, or to its top
            return min(abs(math.dist(point[:2], ob.center) - ob.radius), abs(point[2] - ob.height_m))
        c, s = math.cos(ob.yaw), math.sin(ob.yaw)
        dx, dy = point[0] - ob.center[0], point[1] - ob.center[1]
        lx, ly = abs(c * dx + s * dy) - 0.5 * ob.size[0], abs(-s * dx + c * dy) - 0.5 * ob.size[1]
        lz = point[2] - ob.height_m
        return abs(max(lx, ly, lz)) if max(lx, ly, lz) <= 0 else math.hypot(max(lx, 0), max(ly, 0), max(lz, 0))
    raise AssertionError(f"unexpected body {name}")


@pytest.mark.parametrize("sensor_z", [0.4, 0.25])
def test_analytic_caster_agrees_with_bullet(any_sim, sensor_z):
    """The closed-form caster returns the rays Bullet returns, from the same bodies, to Bullet's ~1 mm.

    Bullet's convex cast stops short of a surface by about a millimetre, by more on a ray that
    meets it at a grazing angle, and reports a hit for some rays that pass within a
    millimetre of a body. Rays whose returns differ more than 2 mm (about 1 in 200) must be
    such grazing rays: the point Bullet returns lies within 2 mm of the exact surface. The
    other way round, a ray that grazes an edge may miss in Bullet and hit here: rarer still.
    Standing people (Bullet's shapes are at rest), of the standard size and of several sizes.
    """
    sim = any_sim
    pp = sim.people
    assert not pp.bodies().swing.any()
    present = np.nonzero(pp.present)[0]
    bodies = [sim.world.person_bodies[sim.ids[i]] for i in present]
    n_returns = n_grazing = n_only_fast = 0
    for k, (x, y, yaw) in enumerate([(0.0, 0.0, 0.3), (2.2, 0.4, 2.5), (5.0, -3.0, -0.7), (-3.2, -2.4, 1.9),
                                     (-9.2, 7.1, 0.0), (2.6, -0.1, 3.1), (1.3, 0.2, 0.0)]):
        sim.world.set_robot_pose(x, y, yaw)
        ref = Lidar(sim.world, replace(sim.lidar.config, caster="bullet"), np.random.default_rng(k))
        fast = Lidar(sim.world, replace(sim.lidar.config, caster="analytic"), np.random.default_rng(k))
        args = (x, y, sensor_z, yaw, k, pp.pos[present], pp.yaw[present], bodies)
        a, b = ref.scan(*args, bodies=pp.bodies(present)), fast.scan(*args, bodies=pp.bodies(present))
        n_only_fast += len(np.setdiff1d(fast.last_rays, ref.last_rays))
        _, ia, ib = np.intersect1d(ref.last_rays, fast.last_rays, return_indices=True)
        ra = np.linalg.norm(a[ia].astype(float), axis=1) - ref.last_noise[ia]  # noiseless ranges
        rb = np.linalg.norm(b[ib].astype(float), axis=1) - fast.last_noise[ib]
        differ = (np.abs(ra - rb) > 2e-3) | (ref.last_bodies[ia] != fast.last_bodies[ib])
        suspects = np.concatenate([np.nonzero(~np.isin(ref.last_rays, fast.last_rays))[0], ia[differ]])
        c, s = math.cos(yaw), math.sin(yaw)
        for i in suspects:
            u = a[i].astype(float)
            u *= 1.0 - ref.last_noise[i] / np.linalg.norm(u)
            point = np.array([x + c * u[0] - s * u[1], y + s * u[0] + c * u[1], sensor_z + u[2]])
            assert _surface_gap(sim, point, int(ref.last_bodies[i])) < 2e-3
        n_returns += len(ref.last_rays)
        n_grazing += len(suspects)
    assert n_returns > 20000 and n_grazing < 0.01 * n_returns and n_only_fast < 0.0005 * n_returns


def test_sized_bodies_show_their_size_in_both_casters(any_sim):
    """Each person's returns reach about their height and no higher, with Bullet's shapes as with the closed form."""
    sim = any_sim
    pp = sim.people
    present = np.nonzero(pp.present)[0]
    bodies = [sim.world.person_bodies[sim.ids[i]] for i in present]
    for caster in ("analytic", "bullet"):
        tops = {i: 0.0 for i in present}
        for k, (x, y, yaw) in enumerate([(0.0, 0.0, 0.3), (0.5, 1.5, 2.0), (-6.0, -1.0, -0.3), (-5.0, 3.0, 0.0)]):
            sim.world.set_robot_pose(x, y, yaw)
            lidar = Lidar(sim.world, replace(sim.lidar.config, caster=caster), np.random.default_rng(k))
            pts = lidar.scan(x, y, 0.4, yaw, k, pp.pos[present], pp.yaw[present], bodies, bodies=pp.bodies(present))
            for i, b in zip(present, bodies, strict=True):
                on = lidar.last_bodies == b
                if on.any():
                    tops[i] = max(tops[i], float(pts[on, 2].max()) + 0.4)
        for i in present:
            assert pp.height_m[i] - 0.12 < tops[i] < pp.height_m[i] + 0.06, (caster, i, tops[i], pp.height_m[i])


def test_people_entry_cut_keeps_every_hit_of_testing_every_part():
    """The analytic caster's height band and horizontal shadow cut only leave out (ray, part) pairs
    that miss: its entries equal, to the bit, the nearest entry over every part of the person."""
    from bt_companion.sim import ray_primitives
    from bt_companion.sim.bodies import Bodies

    rng = np.random.default_rng(7)
    p = 6
    bodies = Bodies(rng.uniform(1.0, 2.1, p), rng.uniform(0.15, 0.35, p), rng.uniform(0, 2 * math.pi, p),
                    rng.uniform(0.0, 0.5, p))
    parts = bodies.parts()
    people_xy = rng.uniform(-4.0, 4.0, (p, 2))
    people_yaw = rng.uniform(-math.pi, math.pi, p)
    x, y, z = 0.3, -0.2, 0.4
    who = np.repeat(np.arange(p), 3000)
    # rays aimed near each person's centre, the azimuth jittered across their width, all elevations
    d = people_xy[who] - np.array([x, y])
    az = np.arctan2(d[:, 1], d[:, 0]) + rng.normal(0.0, 0.12, len(who))
    ca, sa = np.cos(az), np.sin(az)
    tn = np.tan(rng.uniform(math.radians(-7), math.radians(52), len(who)))
    h = Lidar._people_entry(x, y, z, ca, sa, tn, people_xy, people_yaw, who, parts)

    c, s = np.cos(people_yaw)[who, None], np.sin(people_yaw)[who, None]
    ax, ay, bx, by = parts.ax[who], parts.ay[who], parts.bx[who], parts.by[who]
    a_x = people_xy[who, :1] + c * ax - s * ay - x
    a_y = people_xy[who, 1:] + s * ax + c * ay - y
    every = ray_primitives.capsule_entry(a_x, a_y, parts.az[who] - z, c * (bx - ax) - s * (by - ay),
                                         s * (bx - ax) + c * (by - ay), parts.bz[who] - parts.az[who],
                                         ca[:, None], sa[:, None], tn[:, None], parts.radius[who])
    expected = every.min(axis=1)
    assert np.isfinite(h).sum() > 1000  # the rays do meet people
    assert np.array_equal(h, expected)
