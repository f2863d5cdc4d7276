"""One simulated episode: the world, the robot, the people, the sensor, the truth and the metrics.

``advance_to(t)`` integrates from the current sim time to t in steps of at most
``physics_dt``, split so that steps end exactly on the sensor's sample times (scans and
oracle samples at 10 Hz are taken at t = k / rate_hz, whatever rate the tree ticks at). Each
step: people walk (social force, seeing the robot where it is), the robot moves under its
last command (a move into a wall or obstacle is refused: the base stops, and the contact is
a collision), bodies are placed, contacts are tested, events change the ground truth, the
metrics are updated, and when due a scan or oracle sample is taken.

Faults (``sim/faults.py``, given as ``faults=``) act here: before each step on the people and
the odometry, at each sample on the scan or the oracle sample, and on every frame the tree
reads. In oracle mode a frame's ``points_t`` is the oracle sample's time, so a stalled
"tracker" makes the frame stale as a stalled LiDAR does.

Bodies (sim/bodies.py): each person's height and shoulder half-width are
``people.height_m`` / ``people.radius_m`` (arrays in ``ids`` order; also each
``scenario.people[i].height_m`` / ``radius_m``, resolved by ``jitter``), and
``people.bodies(idx)`` gives their current gait state for posing. The LiDAR's closed-form
caster poses walking bodies (legs and arms swing); Bullet's shapes, which contacts (the
collision metrics) are tested on, are each person's body at rest.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from bt_companion.io import SensorExtrinsic, SensorFrame, sensor_pose_in_odom
from bt_companion.model import RobotState, Track
from bt_companion.sim.bodies import MAX_SWING_RAD, Bodies
from bt_companion.sim.faults import EpisodeFaults, FaultPlan
from bt_companion.sim.lidar import Lidar, LidarConfig
from bt_companion.sim.metrics import EpisodeMetrics
from bt_companion.sim.oracle import OracleConfig, OracleTracker
from bt_companion.sim.people import People, SocialForceParams
from bt_companion.sim.robot import BaseLimits, Robot
from bt_companion.sim.scenario import COMPANION, Scenario, jitter
from bt_companion.sim.world import ROBOT_RADIUS_M, World

PERCEPTION_MODES = ("lidar", "oracle")
ZERO_COMMAND = 1e-3  # |v| below this (m/s, rad/s) is a zero command


@dataclass(frozen=True)
class SimConfig:
    """How to simulate: perception mode, step length, sensor and oracle parameters."""

    perception: str = "oracle"
    physics_dt: float = 0.05
    lidar: LidarConfig = field(default_factory=LidarConfig)
    oracle: OracleConfig = field(default_factory=OracleConfig)
    extrinsic: SensorExtrinsic = field(default_factory=lambda: SensorExtrinsic(z=0.4))
    social_force: SocialForceParams = field(default_factory=SocialForceParams)
    gui: bool = False


class Simulation:
    """A running episode; call ``close()`` (or use it as a context manager) to free pybullet."""

    def __init__(self, scenario: Scenario, seed: int, config: SimConfig | None = None,
                 faults: FaultPlan | None = None) -> None:
        self.config = config or SimConfig()
        if self.config.perception not in PERCEPTION_MODES:
            raise ValueError(f"perception must be one of {PERCEPTION_MODES}, got {self.config.perception!r}")
        self.seed = seed
        self.nominal = scenario
        # 0 jitter, 1 range noise, 2 oracle, 3 odometry; 4 body heights, 5 LiDAR dropout (spawned after the
        # first four, which stay what they were: SeedSequence children are numbered)
        streams = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(6)]
        self.scenario = jitter(scenario, streams[0], body_rng=streams[4])
        sc = self.scenario
        self.ids = [p.id for p in sc.people]
        self.world = World(sc, self.ids, gui=self.config.gui)
        self.people = People(sc.people, self.world.geometry, self.config.social_force)
        rs = sc.robot
        limits = BaseLimits(max_speed_mps=rs.max_speed_mps, max_accel_mps2=rs.max_accel_mps2,
                            max_yaw_rate_rps=rs.max_yaw_rate_rps)
        self.robot = Robot(rs.start, limits, rs.odom_noise, streams[3])
        lidar_cfg = self.config.lidar
        if sc.randomize.lidar_dropout > 0.0:  # the scenario's dropout replaces the config's
            lidar_cfg = replace(lidar_cfg, dropout=sc.randomize.lidar_dropout)
        self.lidar = Lidar(self.world, lidar_cfg, streams[1], dropout_rng=streams[5]) \
            if self.config.perception == "lidar" else None
        # how far each body can reach out from its centre, limbs at full swing: the contact prefilter
        n = len(self.ids)
        swung = Bodies(self.people.height_m, self.people.radius_m, np.full(n, 0.5 * math.pi),
                       np.full(n, MAX_SWING_RAD))
        self.person_reach_m = np.maximum(swung.parts().reach(), swung.at_rest().parts().reach())
        self.oracle = OracleTracker(self.ids, self.config.oracle, streams[2])
        self.metrics = EpisodeMetrics()
        self.metrics.newcomers = frozenset(f"person{e.person}" for e in sc.events
                                           if e.kind == "joins" and e.group == COMPANION)
        self.truth_group: dict[int, str | None] = {p.id: p.group for p in sc.people}
        self.left: set[int] = set()  # people who left the companion group by an event
        self._events = list(sc.events)
        self._next_event = 0
        self.t = 0.0
        self.steps = 0
        self.distance_m = 0.0  # path length the robot drove
        self.scan_count = 0
        self.points: np.ndarray | None = None
        self.points_t: float | None = None
        self.oracle_t: float | None = None  # time of the last oracle sample (as delivered)
        self.contacts: set[str] = set()
        self.listeners: list[Callable[[Simulation], None]] = []  # called at each sensor sample time
        self._sample_period = 1.0 / self.config.lidar.rate_hz
        self._next_sample_k = 0
        self._obstacle_world = self.world.geometry.outline_points(0.1)
        self._obstacle_cache: tuple[tuple[float, ...], np.ndarray] | None = None
        self.faults = EpisodeFaults(faults, seed, self) if faults is not None and faults.faults else None
        self.world.set_robot_pose(self.robot.x, self.robot.y, self.robot.yaw)
        self.people.present = (self.people.appears <= 0.0) & (self.people.vanishes > 0.0)
        self._place_people()
        self._apply_events()
        self._sample()

    # ------------------------------------------------------------------ truth

    def companions(self) -> frozenset[int]:
        """Ground-truth current companion members: in the companion group and present now."""
        return frozenset(pid for i, pid in enumerate(self.ids)
                         if self.truth_group[pid] == COMPANION and self.people.present[i])

    def event_list(self) -> list[tuple[float, int, str]]:
        """Scenario events as (t, person, kind) for the metrics, companion-group events only."""
        return [(e.t_s, e.person, e.kind) for e in self.scenario.events if e.group == COMPANION]

    def _apply_events(self) -> None:
        while self._next_event < len(self._events) and self._events[self._next_event].t_s <= self.t + 1e-9:
            ev = self._events[self._next_event]
            group = ev.group if ev.kind == "joins" else None
            if ev.kind == "leaves" and self.truth_group[ev.person] != ev.group:
                group = self.truth_group[ev.person]
            if ev.kind == "leaves" and ev.group == COMPANION and self.truth_group[ev.person] == COMPANION:
                self.left.add(ev.person)
            elif ev.kind == "joins" and ev.group == COMPANION:
                self.left.discard(ev.person)
            self.truth_group[ev.person] = group
            self.people.set_group(ev.person, group)
            self._next_event += 1

    # ------------------------------------------------------------------ stepping

    def advance_to(self, t_end: float) -> None:
        """Step the physics from now to ``t_end`` (no-op if t_end is not in the future)."""
        dt_max = self.config.physics_dt
        while self.t < t_end - 1e-9:
            t_sample = self._next_sample_k * self._sample_period
            # land exactly on sample times and on t_end, so sim time does not drift by float sums
            target = min(self.t + dt_max, t_end, max(t_sample, self.t + 1e-6))
            self.step(target - self.t, t_after=target)

    def step(self, dt: float, t_after: float | None = None) -> None:
        """One physics step of length dt (``t_after``: the exact time it ends, if known)."""
        if self.faults is not None:
            self.faults.before_step(self.t)
        robot_xy = np.array([self.robot.x, self.robot.y])
        speed0 = math.hypot(self.robot.vx, self.robot.vy)
        self.people.step(self.t, dt, robot_xy)
        proposal = self.robot.propose(self.t, dt)
        speed = max(speed0, math.hypot(proposal[3], proposal[4]))
        self.world.set_robot_pose(proposal[0], proposal[1], proposal[2])
        blocked = self._static_contacts(proposal[0], proposal[1])
        if blocked:
            self.world.set_robot_pose(self.robot.x, self.robot.y, self.robot.yaw)
            self.robot.block()
            self.robot.apply((self.robot.x, self.robot.y, self.robot.yaw, 0.0, 0.0, 0.0), dt)
        else:
            self.distance_m += math.hypot(proposal[0] - self.robot.x, proposal[1] - self.robot.y)
            self.robot.apply(proposal, dt)
        self._place_people()
        contacts = {self.world.body_names[b] for b in blocked} | self._people_contacts()
        self.contacts = contacts
        self.t = self.t + dt if t_after is None else t_after
        self.steps += 1
        self._apply_events()
        members = self.companions()
        pp = self.people
        mxy = np.array([pp.pos[pp.index[m]] for m in members]).reshape(-1, 2)
        others = [i for i, pid in enumerate(self.ids) if pp.present[i] and pid not in members]
        leavers = [i for i in others if self.ids[i] in self.left]
        target = self.robot.target(self.t)
        self.metrics.update(self.t, dt, np.array([self.robot.x, self.robot.y]), mxy, contacts,
                            others_xy=pp.pos[others], leaver_xy=pp.pos[leavers], robot_speed=speed,
                            data_age_s=self.t - self.data_time(),
                            command_zero=all(abs(v) < ZERO_COMMAND for v in target))
        if self.t >= self._next_sample_k * self._sample_period - 1e-9:
            self._sample()

    def _static_contacts(self, x: float, y: float) -> list[int]:
        geo = self.world.geometry
        x0, x1, y0, y1 = geo.bounds
        r = ROBOT_RADIUS_M + 0.05
        near_wall = (y - y0 < r, y1 - y < r, x - x0 < r, x1 - x < r)  # the order of World's wall bodies
        cands = [body for flag, body in zip(near_wall, self.world.static_bodies[:4], strict=True) if flag]
        for (cx, cy, rho), body in zip(geo.obstacle_circles, self.world.obstacle_bodies, strict=True):
            if math.hypot(cx - x, cy - y) < rho + r:
                cands.append(body)
        return self.world.robot_contacts(cands) if cands else []

    def _people_contacts(self) -> set[str]:
        pp = self.people
        idx = np.nonzero(pp.present)[0]
        if len(idx) == 0:
            return set()
        d = np.linalg.norm(pp.pos[idx] - np.array([self.robot.x, self.robot.y])[None, :], axis=1)
        near = idx[d < ROBOT_RADIUS_M + self.person_reach_m[idx] + 0.05]
        if len(near) == 0:
            return set()
        bodies = [self.world.person_bodies[self.ids[i]] for i in near]
        return {self.world.body_names[b] for b in self.world.robot_contacts(bodies)}

    def _place_people(self) -> None:
        pp = self.people
        for i, pid in enumerate(self.ids):
            self.world.set_person(pid, pp.pos[i, 0], pp.pos[i, 1], pp.yaw[i], bool(pp.present[i]))

    def _sample(self) -> None:
        """Sensor sample time: an oracle sample (always, also for the recorder) and a scan in lidar mode."""
        pp = self.people
        faults = self.faults if self.config.perception == "oracle" else None
        sampled = pp.pos if faults is None else faults.oracle_sample(pp.pos, self.t)
        if sampled is not None:  # None: a missing sample (a fault); the last one stays
            self.oracle.sample(self.t, sampled, pp.vel, pp.present)
            self.oracle_t = self.t
        if self.lidar is not None:
            ext = self.config.extrinsic
            c, s = math.cos(self.robot.yaw), math.sin(self.robot.yaw)
            sx = self.robot.x + c * ext.x - s * ext.y
            sy = self.robot.y + s * ext.x + c * ext.y
            present = np.nonzero(pp.present)[0]
            points = self.lidar.scan(sx, sy, ext.z, self.robot.yaw + ext.yaw, self.scan_count, pp.pos[present],
                                     pp.yaw[present],  # as _place_people placed the bodies
                                     [self.world.person_bodies[self.ids[i]] for i in present],
                                     bodies=pp.bodies(present))
            if self.faults is not None:
                points = self.faults.scan(points, self.t)
            if points is not None:  # None: a missing scan (a fault); the last one stays, with its stamp
                self.points = points
                self.points_t = self.t
        self.scan_count += 1
        self._next_sample_k += 1
        for fn in self.listeners:
            fn(self)

    # ------------------------------------------------------------------ sensing for RobotIO

    def data_time(self) -> float:
        """When the newest measurements the tree reads were taken: odometry, and the scan or oracle sample."""
        odom_t = self.faults.odom_time(self.t) if self.faults is not None else self.t
        sensor_t = self.points_t if self.config.perception == "lidar" else self.oracle_t
        return min(odom_t, self.t if sensor_t is None else sensor_t)

    def robot_state(self) -> RobotState:
        return self.robot.state(self.t)

    def oracle_tracks(self, rot: np.ndarray | None = None, trans: np.ndarray | None = None) -> tuple[Track, ...]:
        """The oracle's tracks in odom (``rot``, ``trans``: another world-to-odom map, for frozen odometry)."""
        if rot is None or trans is None:
            rot, trans = self.robot.world_to_odom()
        return self.oracle.tracks(rot, trans, np.array([self.robot.x, self.robot.y]))

    def oracle_obstacles(self, rot: np.ndarray | None = None, trans: np.ndarray | None = None) -> np.ndarray:
        """Ground-truth obstacle outline points within sensor range, in odom (or by the given map)."""
        if rot is not None and trans is not None:
            pts = self._obstacle_world
            d2 = np.sum((pts - np.array([self.robot.x, self.robot.y])) ** 2, axis=1)
            return pts[d2 <= self.config.oracle.range_m ** 2] @ rot.T + trans
        key = (self.scan_count, self.robot.x, self.robot.y, self.robot.yaw, self.robot.ox, self.robot.oy)
        if self._obstacle_cache is not None and self._obstacle_cache[0] == key:
            return self._obstacle_cache[1]
        rot, trans = self.robot.world_to_odom()
        pts = self._obstacle_world
        d2 = np.sum((pts - np.array([self.robot.x, self.robot.y])) ** 2, axis=1)
        out = pts[d2 <= self.config.oracle.range_m ** 2] @ rot.T + trans
        out.setflags(write=False)  # shared between reads: nobody may change it in place
        self._obstacle_cache = (key, out)
        return out

    def sensor_frame(self) -> SensorFrame:
        """What RobotIO.read() returns now."""
        state = self.robot_state()
        if self.config.perception == "oracle":
            frame = SensorFrame(t=self.t, robot=state, points=None, points_t=self.oracle_t,
                                extrinsic=self.config.extrinsic, tracks=self.oracle_tracks(),
                                obstacles=self.oracle_obstacles(), mode="oracle")
        else:
            frame = SensorFrame(t=self.t, robot=state, points=self.points, points_t=self.points_t,
                                extrinsic=self.config.extrinsic, tracks=None, obstacles=None, mode="lidar")
        return frame if self.faults is None else self.faults.frame(frame)

    def sensor_pose(self):
        return sensor_pose_in_odom(self.robot_state(), self.config.extrinsic)

    # ------------------------------------------------------------------ lifetime

    def close(self) -> None:
        self.world.close()

    def __enter__(self) -> Simulation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
