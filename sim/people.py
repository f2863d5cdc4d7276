"""People who walk like people: a vectorised social-force model with groups.

Why not pysocialforce: it is not installed here (and the brief forbids installing), and its
known gotchas (it sets the root logger to DEBUG and writes ``file.log`` in the working
directory on import; its step is 0.4 s unless configured; agents starting at zero speed never
move) would all need working around. The model below is small, has no global side effects,
steps at the simulator's rate, and for 12-20 people costs a few tens of microseconds a step
because every interaction is a numpy array operation over all pairs at once.

The forces (accelerations, m/s^2), after Helbing & Molnar (1995) and Moussaid et al. (2010):
- goal: ``(v0 e - v) / tau`` with ``e`` toward a point 2 m ahead on the current leg of the
  path (so a person pushed aside returns to their line rather than drifting off it); at the
  end of the path (or while waiting at a waypoint) ``-v / tau``: the person stops and stands.
- people: ``A exp((r - d) / B) n`` with anisotropy ``lambda + (1 - lambda)(1 + cos phi) / 2``
  (people ahead matter more than people behind); weaker between members of one group, who
  walk closer than strangers.
- obstacles and walls: the same exponential from the nearest point of each segment / circle.
- the robot: the same exponential from its bounding circle, plus a steering term that makes
  a person veer early around a robot standing in their way (a head-on repulsion alone only
  slows them down until they push into it).
- group coherence: members of a group who walk the same way (their desired directions agree)
  are pulled toward the centroid of the others when they drift further than a comfortable
  spread, and adjust their speed to stay level with the group (a member more than a metre
  ahead slows down, one more than a metre behind speeds up): the behaviour that keeps real
  groups together over 30 m, while leaving room for scripted formations such as a line.
Speeds are capped at 1.3 v0, as in Helbing's model.

Bodies differ in size (``height_m``, ``radius_m``: sim/bodies.py): each person's "social"
radius is ``person_radius_m`` plus how much wider their body is than the standard one
(0.225 m), so a broad person keeps more room and a child less, and the standard body keeps
exactly the old value (0.3 m): scenarios without sizes walk as before, to the bit. The gait
phase each body is posed with advances with the distance each person walks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bt_companion.sim import bodies as body_model
from bt_companion.sim.scenario import PersonSpec
from bt_companion.sim.world import ROBOT_RADIUS_M, StaticGeometry


@dataclass(frozen=True)
class SocialForceParams:
    """Model constants; defaults give walking at ~1.1 m/s with realistic spacing."""

    tau_s: float = 0.5
    person_a: float = 2.0
    person_b: float = 0.3
    person_radius_m: float = 0.3  # "social" radius of the standard body, a little more than its 0.225 m
    group_repulsion_factor: float = 0.25
    anisotropy: float = 0.35
    obstacle_a: float = 4.0
    obstacle_b: float = 0.2
    robot_a: float = 1.5
    robot_b: float = 0.3
    steer_gain: float = 2.5
    steer_range_m: float = 3.5
    steer_clearance_m: float = 0.6
    standing_factor: float = 0.3  # a standing person gives way, but far less than a walking one
    coherence_k: float = 1.0
    coherence_spread_m: float = 0.7
    speed_match_gain: float = 0.4
    speed_match_tolerance_m: float = 1.0  # scripted formations (a line) may spread this far
    arrive_m: float = 0.3
    look_ahead_m: float = 2.0
    max_speed_factor: float = 1.3


class People:
    """State of all people of a scenario (present or not), stepped by ``step(t, dt, robot_xy)``."""

    def __init__(self, specs: tuple[PersonSpec, ...], geometry: StaticGeometry,
                 params: SocialForceParams | None = None) -> None:
        self.specs = specs
        self.ids = [p.id for p in specs]
        self.index = {pid: i for i, pid in enumerate(self.ids)}
        self.geometry = geometry
        self.p = params or SocialForceParams()
        n = len(specs)
        self.pos = np.array([s.start for s in specs], dtype=float).reshape(n, 2)
        self.vel = np.zeros((n, 2))
        self.yaw = np.zeros(n)
        for i, s in enumerate(specs):  # face the first waypoint
            if s.path:
                self.yaw[i] = math.atan2(s.path[0].y - s.start[1], s.path[0].x - s.start[0])
        # body sizes (the scenario's, resolved) and the gait phase that poses them (sim/bodies.py)
        sizes = [body_model.resolve_size(s.height_m, s.radius_m) for s in specs]
        self.height_m = np.array([h for h, _ in sizes], dtype=float).reshape(n)
        self.radius_m = np.array([r for _, r in sizes], dtype=float).reshape(n)
        self.gait_phase = np.zeros(n)
        self._social_r = self.p.person_radius_m + (self.radius_m - body_model.DEFAULT_RADIUS_M)
        self.wp_index = np.zeros(n, dtype=int)
        self.wait_until = np.full(n, -1.0)
        self.appears = np.array([s.appears_s for s in specs])
        self.vanishes = np.array([math.inf if s.vanishes_s is None else s.vanishes_s for s in specs])
        self.walk_from = self.appears + np.array([s.start_delay_s for s in specs])
        self.present = np.zeros(n, dtype=bool)
        # Switches for faults (sim/faults.py): who avoids the robot at all, and a walking speed that
        # overrides the path's (NaN: none). People who ignore the robot walk into it.
        self.attentive = np.ones(n, dtype=bool)
        self.sprint_mps = np.full(n, np.nan)
        # Walking-group labels for coherence (changed by events); -1 = walks alone.
        self._labels: dict[str, int] = {}
        self.group_label = np.array([self._label(s.group) for s in specs], dtype=int)
        self._seg = geometry.segments
        self._circ = geometry.circles
        ab = self._seg[:, 2:] - self._seg[:, :2]
        self._seg_parts = (self._seg[:, 0], self._seg[:, 1], ab[:, 0], ab[:, 1],
                           1.0 / np.maximum(ab[:, 0] ** 2 + ab[:, 1] ** 2, 1e-12))
        self._wp_xy = np.zeros((n, 2))
        self._seg_a = self.pos.copy()  # where the current leg of the path starts
        self._wp_speed = np.zeros(n)
        self._wp_stop = np.zeros(n, dtype=bool)
        self._done = np.zeros(n, dtype=bool)
        for i in range(n):
            self._load_waypoint(i)

    def _label(self, group: str | None) -> int:
        if group is None:
            return -1
        return self._labels.setdefault(group, len(self._labels))

    def bodies(self, idx: np.ndarray | slice = slice(None)) -> body_model.Bodies:
        """The bodies of the people ``idx`` selects as they are now: sizes, gait phase, swing by speed."""
        v = self.vel[idx]
        return body_model.Bodies(self.height_m[idx], self.radius_m[idx], self.gait_phase[idx],
                             body_model.swing_amplitude(np.sqrt(v[:, 0] ** 2 + v[:, 1] ** 2)))

    def set_group(self, pid: int, group: str | None) -> None:
        """Change the walking group a person coheres with (a ``leaves``/``joins`` event)."""
        self.group_label[self.index[pid]] = self._label(group)

    # ------------------------------------------------------------------ goals

    def _load_waypoint(self, i: int) -> None:
        """Cache person i's current waypoint in the arrays the vectorised step reads."""
        s = self.specs[i]
        k = self.wp_index[i]
        if k >= len(s.path):
            self._wp_xy[i] = self.pos[i]
            self._wp_speed[i] = 0.0
            self._wp_stop[i] = True
            self._done[i] = True
            return
        wp = s.path[k]
        if k > 0:
            self._seg_a[i] = (s.path[k - 1].x, s.path[k - 1].y)
        self._wp_xy[i] = (wp.x, wp.y)
        self._wp_speed[i] = wp.speed_mps if wp.speed_mps is not None else s.speed_mps
        # slow down over the last metre before a stop, so people do not overshoot it
        self._wp_stop[i] = k == len(s.path) - 1 or wp.wait_s > 0

    def _desired(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Unit desired directions (n, 2) and desired speeds (n,); advances waypoints."""
        dx = self._wp_xy[:, 0] - self.pos[:, 0]
        dy = self._wp_xy[:, 1] - self.pos[:, 1]
        dist = np.sqrt(dx * dx + dy * dy)
        active = self.present & (t >= self.walk_from) & (t >= self.wait_until) & ~self._done
        arrived = active & (dist <= self.p.arrive_m)
        if arrived.any():
            for i in np.nonzero(arrived)[0]:
                wp = self.specs[i].path[self.wp_index[i]]
                self.wp_index[i] += 1
                if wp.wait_s > 0:
                    self.wait_until[i] = t + wp.wait_s
                self._load_waypoint(int(i))
                active[i] = (not self._done[i]) and t >= self.wait_until[i]
            dx = self._wp_xy[:, 0] - self.pos[:, 0]
            dy = self._wp_xy[:, 1] - self.pos[:, 1]
            dist = np.sqrt(dx * dx + dy * dy)
        # steer to a point look-ahead metres further along the leg: people come back to their line
        # after stepping aside, instead of drifting off it under a steady sideways push
        leg = self._wp_xy - self._seg_a
        leg_len = np.maximum(np.sqrt(leg[:, 0] ** 2 + leg[:, 1] ** 2), 1e-9)
        rel = self.pos - self._seg_a
        frac = (rel[:, 0] * leg[:, 0] + rel[:, 1] * leg[:, 1]) / leg_len**2 + self.p.look_ahead_m / leg_len
        frac = np.minimum(np.maximum(frac, 0.0), 1.0)
        ax = self._seg_a[:, 0] + frac * leg[:, 0] - self.pos[:, 0]
        ay = self._seg_a[:, 1] + frac * leg[:, 1] - self.pos[:, 1]
        ad = np.sqrt(ax * ax + ay * ay)
        tiny = ad < 1e-6
        ax = np.where(tiny, dx, ax)
        ay = np.where(tiny, dy, ay)
        ad = np.where(tiny, dist, ad)
        scale = np.where(active, 1.0 / np.maximum(ad, 1e-9), 0.0)
        e = np.stack([ax * scale, ay * scale], axis=1)
        v0 = np.where(active, self._wp_speed * np.where(self._wp_stop, np.minimum(1.0, dist), 1.0), 0.0)
        return e, v0

    # ------------------------------------------------------------------ forces

    # Forces work on x and y components as separate 2D arrays: with 12-20 people every array
    # is tiny, so the cost is the number of numpy calls, not arithmetic; einsum and 3D arrays
    # would double it.

    def _people_force(self, pos: np.ndarray, heading: np.ndarray, lab: np.ndarray, social_r: np.ndarray) -> np.ndarray:
        p = self.p
        dx = pos[:, 0:1] - pos[:, 0]  # (i, j): i - j
        dy = pos[:, 1:2] - pos[:, 1]
        dist = np.sqrt(dx * dx + dy * dy)
        np.fill_diagonal(dist, np.inf)
        inv = 1.0 / np.maximum(dist, 1e-6)
        mag = p.person_a * np.exp((social_r[:, None] + social_r - dist) / p.person_b)
        # anisotropy: cos of the angle between i's heading and the direction to j
        cos_phi = -(dx * heading[:, 0:1] + dy * heading[:, 1:2]) * inv
        mag *= p.anisotropy + (1 - p.anisotropy) * 0.5 * (1 + cos_phi)
        same = (lab[:, None] == lab) & (lab[:, None] >= 0)
        mag[same] *= p.group_repulsion_factor
        mag *= inv
        return np.stack([(mag * dx).sum(axis=1), (mag * dy).sum(axis=1)], axis=1)

    def _heading(self, idx: np.ndarray | slice, e: np.ndarray) -> np.ndarray:
        """Walking direction: the velocity's, else the desired one, else the body's yaw."""
        v = self.vel[idx]
        speed = np.sqrt(v[:, 0] ** 2 + v[:, 1] ** 2)
        h = np.where((np.abs(e[:, 0]) + np.abs(e[:, 1]) > 0)[:, None], e,
                     np.stack([np.cos(self.yaw[idx]), np.sin(self.yaw[idx])], axis=1))
        moving = speed > 0.1
        h[moving] = v[moving] / speed[moving, None]
        return h

    def _static_force(self, pos: np.ndarray, social_r: np.ndarray) -> np.ndarray:
        p = self.p
        rad = social_r[:, None]
        fx = np.zeros(len(pos))
        fy = np.zeros(len(pos))
        px, py = pos[:, 0:1], pos[:, 1:2]
        if len(self._seg):
            ax, ay, abx, aby, inv_ab2 = self._seg_parts
            s = np.minimum(np.maximum(((px - ax) * abx + (py - ay) * aby) * inv_ab2, 0.0), 1.0)
            dx = px - (ax + s * abx)
            dy = py - (ay + s * aby)
            d = np.maximum(np.sqrt(dx * dx + dy * dy), 1e-6)
            w = p.obstacle_a * np.exp((rad - d) / p.obstacle_b) / d
            fx += (w * dx).sum(axis=1)
            fy += (w * dy).sum(axis=1)
        if len(self._circ):
            dx = px - self._circ[:, 0]
            dy = py - self._circ[:, 1]
            dc = np.maximum(np.sqrt(dx * dx + dy * dy), 1e-6)
            d = np.maximum(dc - self._circ[:, 2], 1e-3)
            w = p.obstacle_a * np.exp((rad - d) / p.obstacle_b) / dc
            fx += (w * dx).sum(axis=1)
            fy += (w * dy).sum(axis=1)
        return np.stack([fx, fy], axis=1)

    def _robot_force(self, pos: np.ndarray, robot_xy: np.ndarray, heading: np.ndarray,
                     social_r: np.ndarray) -> np.ndarray:
        p = self.p
        dx = pos[:, 0] - robot_xy[0]
        dy = pos[:, 1] - robot_xy[1]
        d = np.maximum(np.sqrt(dx * dx + dy * dy), 1e-6)
        hx, hy = heading[:, 0], heading[:, 1]
        ahead = -(dx * hx + dy * hy)  # > 0: the robot is in front of the person
        lateral = dx * hy - dy * hx  # > 0: the robot is on the person's left
        mag = p.robot_a * np.exp((social_r + ROBOT_RADIUS_M - d) / p.robot_b)
        mag *= (p.anisotropy + (1 - p.anisotropy) * 0.5 * (1 + ahead / d)) / d
        # steering: a robot ahead on the path is passed, not pushed against. A pure repulsion
        # acting head-on only slows a person down; people instead veer early to the side the
        # robot is not on (to their right when it is dead ahead).
        clear = ROBOT_RADIUS_M + social_r + p.steer_clearance_m
        w = (np.minimum(np.maximum(1.0 - ahead / p.steer_range_m, 0.0), 1.0) * (ahead > 0)
             * np.maximum(1.0 - np.abs(lateral) / clear, 0.0))
        steer = p.steer_gain * w * np.where(lateral > 0, -1.0, 1.0)  # -1: veer right
        return np.stack([mag * dx - steer * hy, mag * dy + steer * hx], axis=1)

    def _coherence(self, idx: np.ndarray | slice, e: np.ndarray, v0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Attraction toward the group's centroid and a speed factor for staying level with it."""
        p = self.p
        n = len(e)
        f = np.zeros((n, 2))
        factor = np.ones(n)
        lab = self.group_label[idx]
        walking = v0 > 0.05
        pos_all = self.pos[idx]
        for g in range(len(self._labels)):
            members = np.nonzero((lab == g) & walking)[0]
            if len(members) < 2:
                continue
            mean_e = e[members].mean(axis=0)
            norm = np.linalg.norm(mean_e)
            if norm < 1e-6:
                continue
            mean_e = mean_e / norm
            together = members[e[members] @ mean_e > 0.8]  # only those walking the same way cohere
            if len(together) < 2:
                continue
            pos = pos_all[together]
            total = pos.sum(axis=0)
            others = (total[None, :] - pos) / (len(together) - 1)
            to_c = others - pos
            dist = np.linalg.norm(to_c, axis=1)
            spread = p.coherence_spread_m * math.sqrt(len(together))
            excess = np.maximum(dist - spread, 0.0)
            f[together] = p.coherence_k * (excess / np.maximum(dist, 1e-6))[:, None] * to_c
            ahead = (pos - pos.mean(axis=0)) @ mean_e  # + ahead of the group, - behind
            excess_ahead = np.sign(ahead) * np.maximum(np.abs(ahead) - p.speed_match_tolerance_m, 0.0)
            factor[together] = np.minimum(np.maximum(1.0 - p.speed_match_gain * excess_ahead, 0.6), 1.25)
        return f, factor

    # ------------------------------------------------------------------ stepping

    def step(self, t: float, dt: float, robot_xy: np.ndarray) -> None:
        """Advance every present person from time t to t + dt."""
        self.present = (t >= self.appears) & (t < self.vanishes)
        if self.present.all():
            idx: np.ndarray | slice = slice(None)  # views, not copies: the common case
        else:
            idx = np.nonzero(self.present)[0]
            self.vel[~self.present] = 0.0
            if len(idx) == 0:
                return
        e_all, v0_all = self._desired(t)
        e, v0 = e_all[idx], v0_all[idx]
        sprint = self.sprint_mps[idx]
        sprinting = np.isfinite(sprint)
        if sprinting.any():
            v0 = np.where(sprinting & (v0 > 0), sprint, v0)
        coh, factor = self._coherence(idx, e, v0)
        vel = self.vel[idx]
        acc = (e * (v0 * factor)[:, None] - vel) * (1.0 / self.p.tau_s)
        pos = self.pos[idx]
        heading = self._heading(idx, e)
        social_r = self._social_r[idx]
        robot_force = self._robot_force(pos, robot_xy, heading, social_r)
        attentive = self.attentive[idx]
        if not attentive.all():
            robot_force[~attentive] = 0.0  # inattentive: neither repelled by nor steering around the robot
        external = self._static_force(pos, social_r) + robot_force + coh
        if len(pos) > 1:
            external += self._people_force(pos, heading, self.group_label[idx], social_r)
        standing = v0 <= 0.0
        if standing.any():
            external[standing] *= self.p.standing_factor
        vel = vel + (acc + external) * dt
        vmax = np.maximum(self.p.max_speed_factor * self._wp_speed[idx], 0.3)  # Helbing: 1.3 x desired speed
        if sprinting.any():
            vmax = np.where(sprinting, np.maximum(vmax, sprint), vmax)
        speed = np.sqrt(vel[:, 0] ** 2 + vel[:, 1] ** 2)
        over = speed > vmax
        if over.any():
            vel[over] *= (vmax[over] / speed[over])[:, None]
            speed = np.minimum(speed, vmax)
        self.vel[idx] = vel
        self.pos[idx] = pos + vel * dt
        self.gait_phase[idx] = body_model.advance_phase(self.gait_phase[idx], speed * dt, self.height_m[idx])
        target = np.arctan2(vel[:, 1], vel[:, 0])
        cur = self.yaw[idx]
        dyaw = (target - cur + math.pi) % (2 * math.pi) - math.pi
        turn = 4.0 * dt  # rad per step: people turn their body at up to 4 rad/s
        self.yaw[idx] = np.where(speed > 0.15, cur + np.minimum(np.maximum(dyaw, -turn), turn), cur)
