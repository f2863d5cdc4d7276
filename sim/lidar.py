"""A Livox MID-360-like 3D LiDAR: scans cast in closed form against the sim's shapes (or by pybullet).

The MID-360 sees 360 deg around and -7 deg to +52 deg vertically, 0.1-40 m, at 10 Hz, with a
non-repetitive pattern. Here a scan is N rays on a golden-ratio spiral over that band; each
scan turns the spiral by the golden angle, so successive scans fill the gaps between earlier
ones as the real sensor's rosette does. Ranges get Gaussian noise (2 cm). Points come back as
an (K, 3) float32 cloud in the sensor frame (x forward, z up), K <= N (rays that return
nothing are dropped, as a real driver drops them).

Two casters (``LidarConfig.caster``), the same scan to Bullet's tolerance:
- ``analytic`` (the default): every body in the world is an upright box, an upright
  cylinder, or made of capsules and a sphere (people: ``sim/bodies.py``, each at their own
  size, legs and arms swinging as they walk), so where a ray first meets one is closed-form
  arithmetic (``sim/ray_primitives.py``), a dozen numpy operations for all the rays near a
  body. The ground (the plane z = 0) and the walls (the inner faces of the bounds rectangle)
  are closed-form too. Only the rays a body's bounding cylinder selects are tested against
  it (shortcuts 1-3 below), and of a person only the parts whose height the ray passes
  there. A whole scan costs a few ms; Bullet's convex casts cost 3-15 us a ray.
- ``bullet``: pybullet's ``rayTestBatch`` against the same bodies, the reference. Its convex
  cast stops about a millimetre short of a surface (more at grazing incidence) and reports a
  hit for some rays that pass within a millimetre of a body; ``tests/test_sim_lidar.py``
  checks that the two differ only there. Bullet's people are fixed shapes at their own
  size in the rest pose (standing, arms down): it does not swing limbs, so with walking
  people the two casters differ by the swing; the agreement test uses standing people.

Returns drop out independently per point with probability ``LidarConfig.dropout`` (dark
clothing, glass), from a random stream of their own, so the range noise is drawn the same
with and without dropout.

Bullet's casting is cut by four exact shortcuts, which change no point:
1. The ground is the plane z = 0, so a ray that hits nothing else ends on it at a range
   known in closed form; rays are cast only up to the ground and the ground point is computed.
2. The walls are the inner faces of the bounds rectangle, so where a ray meets a wall (or
   passes over it) is exact arithmetic too; wall returns are computed, and rays are cast
   only up to the wall.
3. A ray that provably cannot hit any other body is not cast: every other body (people,
   obstacles) lies inside a vertical bounding cylinder, and a ray can only hit it if its
   azimuth is within the cylinder's angular width, it reaches the cylinder's nearest
   distance, and it is still below the cylinder's top there. Rays are kept sorted by
   azimuth, so the rays within each body's width are found by binary search.
4. Of those rays, one that provably misses every real shape is not cast either (given the
   people's headings): each obstacle's box or cylinder, each part of each person (legs,
   torso halves, shoulders, arms, head, in the rest pose Bullet's bodies have) and the
   robot's body, each widened by 3 cm, are tested exactly (``_may_hit_any``). About a
   third of the rays inside the bounding cylinders miss (beside
   a box, over its top, between a person's legs, around the head), and a miss costs Bullet
   about 3 us, a hit on a box 3 us, on a person 7-10 us, on a cylinder ~15 us (its convex
   cast). What step 4 may drop is only ever a ray Bullet would return empty: a ray ending
   at a wall stays cast (Bullet meets the wall a hair before the computed point), and the
   cylinders of step 3 are kept as they are, so the same rays as before are cast, bar the
   empty ones, and the cloud is the same to the bit.
Everything else is cast by Bullet against the real shapes. ``cull=False`` casts every ray
to the ground or to full range; tests check both give the same cloud.

Each call of ``rayTestBatch`` takes at most 16,000 rays: at 16,384 pybullet silently
returns nothing for numpy input.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from operator import itemgetter

import numpy as np
import pybullet as pb

from bt_companion.sim import ray_primitives
from bt_companion.sim.bodies import Bodies, BodyParts
from bt_companion.sim.world import (
    ROBOT_CLEARANCE_M,
    ROBOT_HEIGHT_M,
    ROBOT_LENGTH_M,
    ROBOT_WIDTH_M,
    World,
)

_BATCH = 16000
_GOLDEN = 0.6180339887498949
# Widening of each body part for the per-part culling: as the bounding cylinder's 3 cm, far
# above the distance at which Bullet's convex cast could report a hit off a surface.
_PART_MARGIN_M = 0.03
_UID, _FRACTION = itemgetter(0), itemgetter(2)  # fields of one rayTestBatch result
# Slack of the analytic caster's horizontal cut (``_people_entry``): far above the rounding of the
# distances it compares, far below any part's size, so it only ever keeps a few pairs more.
_SHADOW_MARGIN_M = 1e-6


@dataclass(frozen=True)
class LidarConfig:
    """Sensor parameters (MID-360 defaults) and ray-casting options."""

    points: int = 20000
    rate_hz: float = 10.0
    fov_down_deg: float = -7.0
    fov_up_deg: float = 52.0
    range_min_m: float = 0.1
    range_max_m: float = 40.0
    range_noise_m: float = 0.02
    #: Bullet's ray-casting threads. One by default: a bench runs an episode a CPU, and a second
    #: thread there only contends. A lone episode on 2 idle cores gains with 2 (s3, LiDAR: real-time
    #: factor 4.4 -> 5.1, results identical: each ray is cast alike), so ``bt-companion sim`` asks
    #: for as many as the process has CPUs, at most 2.
    threads: int = 1
    cull: bool = True
    #: ``analytic``: exact closed-form hits on the sim's primitive shapes (sim/ray_primitives.py),
    #: ~10x cheaper than Bullet's convex casts; ``bullet``: pybullet's ``rayTestBatch``, the
    #: reference (``threads`` and ``cull`` apply to it only). They agree to Bullet's convex-cast
    #: tolerance (~1 mm) on the same returns; tests check it.
    caster: str = "analytic"
    #: The share of returns lost, independently per point (0: none), as on dark clothing.
    dropout: float = 0.0


class Lidar:
    """Casts one scan at a time from a sensor pose in the world."""

    def __init__(self, world: World, config: LidarConfig, rng: np.random.Generator,
                 dropout_rng: np.random.Generator | None = None) -> None:
        """``rng`` draws the range noise; ``dropout_rng`` the dropped returns (default: a child of ``rng``'s
        seed, which leaves ``rng``'s own draws as they are)."""
        if not 1 <= config.points <= 2_000_000:
            raise ValueError(f"lidar points must be in 1..2e6, got {config.points}")
        if config.caster not in ("analytic", "bullet"):
            raise ValueError(f"lidar caster must be 'analytic' or 'bullet', got {config.caster!r}")
        if not 0.0 <= config.dropout < 1.0:
            raise ValueError(f"lidar dropout must be in [0, 1), got {config.dropout!r}")
        self.world = world
        self.config = config
        self.rng = rng
        self.dropout_rng = dropout_rng if dropout_rng is not None else rng.spawn(1)[0]
        n = config.points
        k = np.arange(n)
        az = (k * _GOLDEN % 1.0) * 2 * math.pi
        lo, hi = math.radians(config.fov_down_deg), math.radians(config.fov_up_deg)
        el = lo + (hi - lo) * (k + 0.5) / n
        order = np.argsort(az, kind="stable")
        self._az = az[order]
        self._caz, self._saz = np.cos(self._az), np.sin(self._az)
        self._cel, self._sel = np.cos(el[order]), np.sin(el[order])
        self._el_step = (hi - lo) / n
        self._work = np.empty((11, n))  # scan()'s per-ray buffers, one row each (see there)
        self._wall_work = np.empty((5, n))  # _candidates()'s
        self.last_bodies = np.zeros(0, dtype=int)  # body hit by each returned point (-1: ground)
        self.last_cast = 0  # rays Bullet cast for the last scan
        self.last_rays = np.zeros(0, dtype=int)  # the ray (index into the pattern) of each returned point
        self.last_noise = np.zeros(0)  # the range noise added to each returned point

    def scan(self, x: float, y: float, z: float, yaw: float, scan_index: int, people_xy: np.ndarray,
             people_yaw: np.ndarray | None = None, people_bodies: Sequence[int] | None = None,
             bodies: Bodies | None = None) -> np.ndarray:
        """One scan from a sensor at (x, y, z) with heading yaw; ``people_xy`` (P, 2) are present people.

        ``people_yaw`` (P,) are the bodies' headings as placed in the world (0 when not given).
        The analytic caster shapes each person from them; Bullet's reads its own bodies, and
        its culling uses them to test each body part on its own (shortcut 4 of the module
        docstring; without them no ray is culled finer than by the bounding cylinders, the
        same cloud either way). ``people_bodies`` (P,), their Bullet body IDs, only label
        ``last_bodies`` for the analytic caster (-2 when not given). ``bodies`` (P people):
        their sizes and gait (default: the standard body, standing); the analytic caster
        poses them, Bullet's culling takes them at rest, as its shapes are.
        """
        cfg = self.config
        n = cfg.points
        off = (scan_index * (1.0 - _GOLDEN) % 1.0) * 2 * math.pi
        d_el = ((scan_index * 0.7548776662466927) % 1.0 - 0.5) * self._el_step
        # rotate the base pattern by angle addition (a trig call on 20k rays costs ~0.1 ms here)
        # Every per-ray array of this block is written into the scan's own buffers (``out=``): the
        # same operations in the same order, so the same numbers, without allocating a dozen
        # 160 kB temporaries a scan, which the allocator hands back to the system and faults in
        # again (measured: a three-operand line on 20k rays took ~100 us in an episode, ~15 us
        # into a buffer).
        ce, se, ca_s, sa_s, ca, sa, reach, ground_slant, ground_h, slant, tmp = self._work
        cd, sd = math.cos(d_el), math.sin(d_el)
        np.subtract(np.multiply(self._cel, cd, out=ce), np.multiply(self._sel, sd, out=tmp), out=ce)
        np.add(np.multiply(self._sel, cd, out=se), np.multiply(self._cel, sd, out=tmp), out=se)
        co, so = math.cos(off), math.sin(off)
        # sensor-frame azimuth
        np.subtract(np.multiply(self._caz, co, out=ca_s), np.multiply(self._saz, so, out=tmp), out=ca_s)
        np.add(np.multiply(self._saz, co, out=sa_s), np.multiply(self._caz, so, out=tmp), out=sa_s)
        cy, sy = math.cos(yaw), math.sin(yaw)
        # world-frame azimuth
        np.subtract(np.multiply(ca_s, cy, out=ca), np.multiply(sa_s, sy, out=tmp), out=ca)
        np.add(np.multiply(sa_s, cy, out=sa), np.multiply(ca_s, sy, out=tmp), out=sa)

        # horizontal reach of each ray: full range, or where it meets the ground (a ray that does not
        # point down gets a negative or infinite "ground range", which `down` leaves out)
        np.multiply(cfg.range_max_m, ce, out=reach)
        down = se < 0
        with np.errstate(divide="ignore"):
            np.divide(z, np.negative(se, out=tmp), out=ground_slant)
        np.multiply(ground_slant, ce, out=ground_h)
        hits_ground = down & (ground_h <= reach)
        np.copyto(reach, np.multiply(ground_h, 1.0 - 1e-5, out=tmp), where=hits_ground)

        slant.fill(np.inf)
        np.copyto(slant, ground_slant, where=hits_ground)
        if bodies is None:
            bodies = Bodies.standard(len(people_xy))
        elif len(bodies) != len(people_xy):
            raise ValueError(f"{len(bodies)} bodies for {len(people_xy)} people")
        parts = (bodies if cfg.caster == "analytic" else bodies.at_rest()).parts()
        if cfg.caster == "analytic":
            tn = np.divide(se, ce, out=tmp)  # tmp's last use above is done
            _, reach, wall_body, per_body = self._candidates(x, y, z, ca, sa, tn, reach, people_xy, off + yaw, parts,
                                                             want_cast=False)
            # the rays that end on a wall: where= writes only those (the same quotient as an indexed
            # assignment, without gathering three arrays); every other ray's wall body is -1 already
            np.divide(reach, ce, out=slant, where=wall_body >= 0)
            body = wall_body
            if people_yaw is None:
                people_yaw = np.zeros(len(people_xy))
            self._first_hits(x, y, z, ca, sa, tn, ce, reach, slant, body, per_body, people_xy, people_yaw,
                             people_bodies, parts)
            self.last_cast = 0
        else:
            body = np.full(n, -1, dtype=int)
            self._cast_bullet(x, y, z, ca, sa, ce, se, reach, slant, body, people_xy, off + yaw, people_yaw, parts)
        ret = np.nonzero(np.isfinite(slant))[0]
        r = slant[ret] + self.rng.normal(0.0, cfg.range_noise_m, size=len(ret))
        ok = (r >= cfg.range_min_m) & (r <= cfg.range_max_m)
        if cfg.dropout > 0.0:  # after the noise: the noise draws are the same with and without dropout
            ok &= self.dropout_rng.random(len(ret)) >= cfg.dropout
        ret, r = ret[ok], r[ok]
        self.last_bodies = body[ret]
        self.last_rays = ret
        self.last_noise = r - slant[ret]
        pts = np.empty((len(r), 3), dtype=np.float32)
        rc = r * ce[ret]
        pts[:, 0] = rc * ca_s[ret]
        pts[:, 1] = rc * sa_s[ret]
        pts[:, 2] = r * se[ret]
        return pts

    def _first_hits(self, x: float, y: float, z: float, ca: np.ndarray, sa: np.ndarray, tn: np.ndarray,
                    ce: np.ndarray, reach: np.ndarray, slant: np.ndarray, body: np.ndarray,
                    per_body: list[np.ndarray], people_xy: np.ndarray, people_yaw: np.ndarray,
                    people_bodies: Sequence[int] | None, parts: BodyParts) -> None:
        """The analytic caster: each ray's first hit on the robot, the obstacles and the people.

        Fills ``slant`` and ``body`` in place where a body comes before the ray's ground or wall
        end (``reach``, horizontal). Only the rays a body's bounding cylinder selected are tested
        against it (``per_body``, from ``_candidates``); a ray selected by several bodies keeps
        the nearest hit, as a cast ray returns what it meets first.
        """
        world, geo = self.world, self.world.geometry
        best = reach.copy()
        best_body = np.full(len(reach), -1, dtype=int)

        def keep(rays: np.ndarray, h: np.ndarray, uid: int) -> None:
            nearer = h < best[rays]
            if nearer.any():
                rays = rays[nearer]
                best[rays] = h[nearer]
                best_body[rays] = uid

        # the robot's own body: only rays that drop to its top within its reach can meet it
        rx, ry, ryaw = world.robot_pose
        top = ROBOT_CLEARANCE_M + ROBOT_HEIGHT_M
        far = math.hypot(x - rx, y - ry) + 0.5 * math.hypot(ROBOT_LENGTH_M, ROBOT_WIDTH_M)
        rays = np.nonzero(z + far * tn <= top)[0] if z > top else np.arange(len(reach))
        if len(rays):
            keep(rays, ray_primitives.upright_box(x, y, z, ca[rays], sa[rays], tn[rays], rx, ry,
                                                  0.5 * ROBOT_LENGTH_M, 0.5 * ROBOT_WIDTH_M, ryaw,
                                                  ROBOT_CLEARANCE_M, top), world.robot_body)
        n_ob = len(geo.obstacle_circles)
        has_boxes = len(geo.obstacle_boxes) == n_ob
        for i in range(n_ob):
            rays = per_body[i]
            if not len(rays):
                continue
            cx, cy, rho = geo.obstacle_circles[i]
            h_top = float(geo.obstacle_tops[i])
            hx, hy, oyaw = geo.obstacle_boxes[i] if has_boxes else (math.nan, math.nan, math.nan)
            if math.isnan(oyaw):  # a cylinder: its footprint is its bounding circle
                one = np.ones(1)
                h = ray_primitives.upright_cylinders(x, y, z, ca[rays], sa[rays], tn[rays], cx * one, cy * one,
                                                     rho * one, 0.0 * one, h_top * one)[0]
            else:
                h = ray_primitives.upright_box(x, y, z, ca[rays], sa[rays], tn[rays], cx, cy, hx, hy, oyaw,
                                               0.0, h_top)
            keep(rays, h, world.obstacle_bodies[i])
        people = per_body[n_ob:]
        if people and any(len(rays) for rays in people):
            rays = np.concatenate(people)
            who = np.repeat(np.arange(len(people)), [len(r) for r in people])
            h = self._people_entry(x, y, z, ca[rays], sa[rays], tn[rays], people_xy, people_yaw, who, parts)
            np.minimum.at(best, rays, h)  # a ray in two people's windows meets the nearer first
            won = np.isfinite(h) & (h == best[rays])
            uid = np.full(len(people), -2) if people_bodies is None else np.asarray(people_bodies, dtype=int)
            best_body[rays[won]] = uid[who[won]]
        hit = best_body != -1
        np.divide(best, ce, out=slant, where=hit)  # the same quotients as slant[hit] = best[hit] / ce[hit]
        np.copyto(body, best_body, where=hit)

    @staticmethod
    def _people_entry(x: float, y: float, z: float, ca: np.ndarray, sa: np.ndarray, tn: np.ndarray,
                      people_xy: np.ndarray, people_yaw: np.ndarray, who: np.ndarray, parts: BodyParts) -> np.ndarray:
        """Where each ray enters the person ``who`` names (inf: misses them): (ray, person) pairs, (M,).

        A body part is tested only on the rays that pass its height while crossing the
        person's bounding cylinder (radius: how far their parts reach out, swinging arms and
        legs included): a ray at knee height there cannot meet the head. Most rays pass two
        to four parts' heights. All the (pair, part) tests go through one vectorised capsule
        entry (the parts differ in size from person to person), then each pair keeps its
        nearest entry.
        """
        k = parts.radius.shape[1]
        c, s = np.cos(people_yaw)[:, None], np.sin(people_yaw)[:, None]
        px, py = people_xy[:, :1], people_xy[:, 1:2]
        # each part's segment from the sensor (A) and its direction (E), in the world frame, (P, parts)
        a_x = px + c * parts.ax - s * parts.ay - x
        a_y = py + s * parts.ax + c * parts.ay - y
        a_z = parts.az - z
        dx, dy = parts.bx - parts.ax, parts.by - parts.ay
        e_x, e_y, e_z = c * dx - s * dy, s * dx + c * dy, parts.bz - parts.az
        z_lo, z_hi = parts.z_range()
        reach = parts.reach()[who]
        along = (people_xy[who, 0] - x) * ca + (people_xy[who, 1] - y) * sa  # to the closest approach
        z_near = z + tn * (along - reach)  # the ray's heights where it may be inside the body
        z_far = z + tn * (along + reach)
        z_min, z_max = np.minimum(z_near, z_far), np.maximum(z_near, z_far)
        band = (z_max[:, None] >= z_lo[who]) & (z_min[:, None] <= z_hi[who])  # (M, parts)
        pair, part = np.nonzero(band)  # pairs in order, each with its parts
        h = np.full(len(who), np.inf)
        if not len(pair):
            return h
        flat = who[pair] * k + part
        # the horizontal cut: a ray meets a part only if its line, seen from above, passes within the
        # part's radius of the part's segment (the capsule's shadow on the ground is that stadium).
        # The signed distances of the segment's ends from the line are one cross product each; a
        # pair whose segment lies wholly on one side, farther than the radius (and a margin far
        # above rounding), cannot hit, and its entry would be inf: leaving it out changes no hit.
        pa_x, pa_y, pe_x, pe_y = a_x.ravel()[flat], a_y.ravel()[flat], e_x.ravel()[flat], e_y.ravel()[flat]
        pca, psa, prad = ca[pair], sa[pair], parts.radius.ravel()[flat]
        d_a = pa_x * psa - pa_y * pca
        d_b = d_a + (pe_x * psa - pe_y * pca)
        near = (np.minimum(np.abs(d_a), np.abs(d_b)) <= prad + _SHADOW_MARGIN_M) | ((d_a > 0.0) != (d_b > 0.0))
        sub = np.flatnonzero(near)
        if not len(sub):
            return h
        pair, flat = pair[sub], flat[sub]
        hp = ray_primitives.capsule_entry(pa_x[sub], pa_y[sub], a_z.ravel()[flat], pe_x[sub], pe_y[sub],
                                          e_z.ravel()[flat], pca[sub], psa[sub], tn[pair], prad[sub])
        first = np.flatnonzero(np.concatenate([[True], pair[1:] != pair[:-1]]))
        h[pair[first]] = np.minimum.reduceat(hp, first)
        return h

    def _cast_bullet(self, x: float, y: float, z: float, ca: np.ndarray, sa: np.ndarray, ce: np.ndarray,
                     se: np.ndarray, reach: np.ndarray, slant: np.ndarray, body: np.ndarray, people_xy: np.ndarray,
                     az_shift: float, people_yaw: np.ndarray | None, parts: BodyParts) -> None:
        """Bullet's ray casts (the reference caster): fills ``slant`` and ``body`` in place."""
        cfg = self.config
        if cfg.cull:
            cast, reach, wall_body, _ = self._candidates(x, y, z, ca, sa, se / ce, reach, people_xy, az_shift,
                                                         parts, people_yaw)
            # a ray that meets a wall below its top ends there (unless Bullet finds a body before it)
            on_wall = wall_body >= 0
            slant[on_wall] = reach[on_wall] / ce[on_wall]
            body[on_wall] = wall_body[on_wall]
        else:
            cast = np.ones(len(ca), dtype=bool)
        idx = np.nonzero(cast)[0]
        self.last_cast = len(idx)
        if len(idx):
            length = reach[idx] / ce[idx]
            frm = np.empty((len(idx), 3))
            frm[:, 0], frm[:, 1], frm[:, 2] = x, y, z
            to = np.stack([x + ce[idx] * ca[idx] * length, y + ce[idx] * sa[idx] * length, z + se[idx] * length],
                          axis=1)
            for s in range(0, len(idx), _BATCH):
                res = pb.rayTestBatch(frm[s:s + _BATCH], to[s:s + _BATCH], numThreads=cfg.threads,
                                      physicsClientId=self.world.client)
                # one tuple a ray: pick the two fields by C-level itemgetters (cheaper than generators)
                uid = np.array(list(map(_UID, res)), dtype=int).reshape(-1)
                frac = np.array(list(map(_FRACTION, res)), dtype=float).reshape(-1)
                sel = idx[s:s + _BATCH]
                hit = uid >= 0
                slant[sel[hit]] = frac[hit] * length[s:s + _BATCH][hit]
                body[sel[hit]] = uid[hit]

    def _candidates(self, x: float, y: float, z: float, ca: np.ndarray, sa: np.ndarray, tan_el: np.ndarray,
                    reach: np.ndarray, people_xy: np.ndarray, az_shift: float, shapes: BodyParts,
                    people_yaw: np.ndarray | None = None, want_cast: bool = True
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray]]:
        """Rays that could hit a body; reach clipped at the walls; the wall body each ray ends on (or -1);
        the rays each body's bounding cylinder selected (obstacles', then people's, in order).

        ``want_cast=False`` (the analytic caster, which reads only the per-body selections) leaves
        the first array all False and skips the culling that only Bullet's casts need.

        The walls are the inner faces of the bounds rectangle, from the ground to ``wall_height_m``:
        where a ray meets them is exact arithmetic, so wall returns are computed, not cast.
        """
        geo = self.world.geometry
        x0, x1, y0, y1 = geo.bounds
        east, north = ca > 0, sa > 0
        tx, ty, t_wall, z_wall, tmp = self._wall_work  # buffers, as in scan(): the same numbers, no temporaries
        # the distance to the wall ahead on each axis: |the gap| / |the direction|, +inf along a wall
        # (a positive gap over +0); the same values as (x1 - x) / ca and (x0 - x) / ca, negation being exact
        tx.fill(x - x0)
        np.copyto(tx, x1 - x, where=east)
        ty.fill(y - y0)
        np.copyto(ty, y1 - y, where=north)
        with np.errstate(divide="ignore", invalid="ignore"):
            np.divide(tx, np.abs(ca, out=tmp), out=tx)
            np.divide(ty, np.abs(sa, out=tmp), out=ty)
        np.maximum(np.minimum(tx, ty, out=t_wall), 0.0, out=t_wall)
        at_wall = t_wall < reach
        np.add(z, np.multiply(t_wall, tan_el, out=z_wall), out=z_wall)
        hits_wall = at_wall & (z_wall <= geo.wall_height_m) & (z_wall >= 0.0)
        walls = self.world.static_bodies[:4]  # World's order: y0, y1, x0, x1 sides
        side = np.where(tx < ty, np.where(east, walls[3], walls[2]), np.where(north, walls[1], walls[0]))
        wall_body = np.where(hits_wall, side, -1)
        reach = np.where(at_wall, t_wall * (1.0 - 1e-7), reach)  # nothing lies beyond the walls
        cast = np.zeros(len(ca), dtype=bool)

        circles = [geo.obstacle_circles]
        tops = [geo.obstacle_tops]
        if len(people_xy):
            circles.append(np.column_stack([people_xy, shapes.reach() + 0.03]))
            tops.append(shapes.top() + 0.02)
        circ = np.concatenate(circles, axis=0)
        top = np.concatenate(tops)
        n = len(self._az)
        two_pi = 2 * math.pi
        per_body: list[np.ndarray] = []  # the rays each bounding cylinder selected
        sel_none = np.zeros(0, dtype=int)
        for (cx, cy, rho), h in zip(circ, top, strict=True):
            dx, dy = cx - x, cy - y
            dist = math.hypot(dx, dy)
            if dist <= rho + 1e-3:
                sel = np.arange(n)
                r_min = 0.0
            else:
                hw = math.asin(rho / dist)
                r_min = dist - rho
                centre = (math.atan2(dy, dx) - az_shift) % two_pi  # in base-pattern azimuth
                lo, hi = centre - hw, centre + hw
                parts = []
                for a, b in ((lo, hi), (lo + two_pi, hi + two_pi), (lo - two_pi, hi - two_pi)):
                    a, b = max(a, 0.0), min(b, two_pi)
                    if a < b:
                        i0, i1 = np.searchsorted(self._az, [a, b])
                        if i1 > i0:
                            parts.append(np.arange(i0, i1))
                if not parts:
                    per_body.append(sel_none)
                    continue
                sel = np.concatenate(parts) if len(parts) > 1 else parts[0]
            ok = (reach[sel] >= r_min) & (z + r_min * tan_el[sel] <= h)
            sel = sel[ok]
            if want_cast:
                cast[sel] = True
            per_body.append(sel)
        if want_cast and people_yaw is not None and len(geo.obstacle_boxes) == len(geo.obstacle_circles):
            idx = np.nonzero(cast)[0]
            # a ray that ends within a millimetre of a wall gets Bullet's hit on it (its convex cast
            # stops 1 mm short of a surface), a hair from the computed one: such rays stay cast,
            # those clipped at a wall and those that end on the ground at its foot alike
            wall_end = ((t_wall[idx] <= reach[idx] + _PART_MARGIN_M)
                        & (z_wall[idx] <= geo.wall_height_m + _PART_MARGIN_M))
            keep = wall_end | self._may_hit_any(idx, x, y, z, ca, sa, tan_el, reach, people_xy, people_yaw,
                                                az_shift, shapes)
            cast[idx[~keep]] = False
        return cast, reach, wall_body, per_body

    def _may_hit_any(self, sel: np.ndarray, x: float, y: float, z: float, ca: np.ndarray, sa: np.ndarray,
                     tan_el: np.ndarray, reach: np.ndarray, people_xy: np.ndarray,
                     people_yaw: np.ndarray, az_shift: float, parts: BodyParts) -> np.ndarray:
        """Which of the rays ``sel`` may hit a body other than the ground and the walls (a mask).

        The bounding cylinders above decide which rays are cast; inside them many rays pass a
        body by (beside a box's sides and over its top, between and beside a person's legs,
        around the head), and each costs Bullet about as much as a hit, ~3 us. This test is
        exact arithmetic on every body's real shape (each obstacle, each part of each person,
        the robot's own body) widened by ``_PART_MARGIN_M`` on every side, so a ray it calls
        a miss cannot hit anything (Bullet's convex cast stops within 1 mm of a surface) and
        Bullet would return no hit for it: not casting it changes no point. Every body is
        tested, not only the one whose cylinder selected the ray, because a cast ray returns
        whatever it meets first.
        """
        geo = self.world.geometry
        m = _PART_MARGIN_M
        hit = np.zeros(len(sel), dtype=bool)
        az = self._az[sel] + az_shift  # world azimuth of each ray (up to whole turns)

        def window(cx: float, cy: float, rho: float) -> np.ndarray:
            """Positions (into sel) of the rays not yet known to hit that pass within rho of (cx, cy)
            (the angular width of that circle, a little wider): a cheap first cut."""
            dx, dy = cx - x, cy - y
            dist = math.hypot(dx, dy)
            if dist <= rho:
                return np.nonzero(~hit)[0]
            off = np.abs((az - math.atan2(dy, dx) + math.pi) % (2 * math.pi) - math.pi)
            return np.nonzero((off <= math.asin(rho / dist) + 1e-6) & ~hit)[0]

        rx, ry, ryaw = self.world.robot_pose
        hx, hy = 0.5 * ROBOT_LENGTH_M + m, 0.5 * ROBOT_WIDTH_M + m
        w = window(rx, ry, math.hypot(hx, hy))
        if len(w):
            hit[w] = self._enters_box(sel[w], x, y, z, ca, sa, tan_el, reach, rx, ry, hx, hy, ryaw,
                                      ROBOT_CLEARANCE_M - m, ROBOT_CLEARANCE_M + ROBOT_HEIGHT_M + m)
        for (cx, cy, rho), h, (hx, hy, yaw) in zip(geo.obstacle_circles, geo.obstacle_tops, geo.obstacle_boxes,
                                                   strict=True):
            w = window(cx, cy, rho + m if math.isnan(yaw) else math.hypot(hx + m, hy + m))
            if not len(w):
                continue
            if math.isnan(yaw):  # a cylinder: its footprint is its bounding circle
                one = np.ones(1)
                hit[w] = self._enters_cylinders(sel[w], x, y, z, ca, sa, tan_el, reach, cx * one, cy * one,
                                                (rho + m) * one, -m * one, (h + m) * one)
            else:
                hit[w] = self._enters_box(sel[w], x, y, z, ca, sa, tan_el, reach, cx, cy, hx + m, hy + m, yaw,
                                          -m, h + m)
        reach_p = parts.reach()
        for i, ((px, py), yaw) in enumerate(zip(people_xy, people_yaw, strict=True)):
            w = window(px, py, reach_p[i] + m)
            if not len(w):
                continue
            c, s = math.cos(yaw), math.sin(yaw)
            ax, ay, bx, by = parts.ax[i], parts.ay[i], parts.bx[i], parts.by[i]
            a_x, a_y = (px + c * ax - s * ay - x)[:, None], (py + s * ax + c * ay - y)[:, None]
            e_x, e_y = (c * (bx - ax) - s * (by - ay))[:, None], (s * (bx - ax) + c * (by - ay))[:, None]
            sw = sel[w]
            # each part widened by the margin: does the cast segment [0, reach] enter it (or start in it)?
            h = ray_primitives.capsule_entry(a_x, a_y, (parts.az[i] - z)[:, None], e_x, e_y,
                                             (parts.bz[i] - parts.az[i])[:, None], ca[sw], sa[sw], tan_el[sw],
                                             (parts.radius[i] + m)[:, None], inside=0.0)
            hit[w] = (h <= reach[sw]).any(axis=0)
        return hit

    @staticmethod
    def _enters_cylinders(sel: np.ndarray, x: float, y: float, z: float, ca: np.ndarray, sa: np.ndarray,
                          tan_el: np.ndarray, reach: np.ndarray, px: np.ndarray, py: np.ndarray, radius: np.ndarray,
                          z_lo: np.ndarray, z_hi: np.ndarray) -> np.ndarray:
        """Rays ``sel`` whose cast segment enters any of the upright cylinders (centres px, py (C,),
        radius (C,), from z_lo to z_hi (C,)): a mask over ``sel``."""
        dx = (px - x)[:, None]
        dy = (py - y)[:, None]
        cas, sas, tn, rc = ca[sel], sa[sel], tan_el[sel], reach[sel]
        along = dx * cas + dy * sas  # horizontal distance to the closest approach, (C, k)
        perp = dx * sas - dy * cas
        w2 = (radius * radius)[:, None] - perp * perp
        w = np.sqrt(np.maximum(w2, 0.0))
        a = np.maximum(along - w, 0.0)  # the horizontal stretch of the ray inside the cylinder
        b = np.minimum(along + w, rc)
        za, zb = z + a * tn, z + b * tn
        near = ((w2 >= 0.0) & (a <= b) & (np.maximum(za, zb) >= z_lo[:, None])
                & (np.minimum(za, zb) <= z_hi[:, None]))
        return near.any(axis=0)

    @staticmethod
    def _enters_box(sel: np.ndarray, x: float, y: float, z: float, ca: np.ndarray, sa: np.ndarray,
                    tan_el: np.ndarray, reach: np.ndarray, cx: float, cy: float, hx: float, hy: float, yaw: float,
                    z_lo: float, z_hi: float) -> np.ndarray:
        """Rays ``sel`` whose cast segment enters the upright box (centre cx, cy, half sizes hx, hy,
        heading yaw, from z_lo to z_hi): slabs in the box's frame, a mask over ``sel``."""
        cb, sb = math.cos(yaw), math.sin(yaw)
        ox, oy = (x - cx) * cb + (y - cy) * sb, (cx - x) * sb + (y - cy) * cb  # the sensor in the box frame
        cas, sas, tn, rc = ca[sel], sa[sel], tan_el[sel], reach[sel]
        a = np.zeros(len(sel))
        b = rc.copy()
        for o, d, half in ((ox, cas * cb + sas * sb, hx), (oy, sas * cb - cas * sb, hy)):
            with np.errstate(divide="ignore", invalid="ignore"):
                t1, t2 = (-half - o) / d, (half - o) / d
            flat = d == 0.0  # parallel to this slab: inside it everywhere or nowhere
            lo = np.where(flat, -np.inf if abs(o) <= half else np.inf, np.minimum(t1, t2))
            hi = np.where(flat, np.inf if abs(o) <= half else -np.inf, np.maximum(t1, t2))
            a = np.maximum(a, lo)
            b = np.minimum(b, hi)
        za, zb = z + a * tn, z + b * tn
        return (a <= b) & (np.maximum(za, zb) >= z_lo) & (np.minimum(za, zb) <= z_hi)
