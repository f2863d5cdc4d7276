"""People who walk like people: a vectorised social-force model with groups.

Why not pysocialforce: it is not installed here (and the brief forbids installing), and its
known gotchas (it sets the root logger to DEBUG and writes ``file.log`` in the working
directory on import; its step is 0.4 s unless configured; agents starting at zero speed never
move) would all need working around. The model below is small, has no global side effects,
steps at the simulator's rate, and for 12-20 people costs a few tens of microseconds a step
because every interaction is a numpy array operation over all pairs at once.

The forces (accelerations, m/s^2), after Helbing & Molnar (1995) and Moussaid et al. (2010):
- goal: ``(v0 e - v) / tau`` toward the current waypoint; at the end of the path (or while
  waiting at a waypoint) ``-v / tau``, i.e. the person stops and stands.
- people: ``A exp((r - d) / B) n`` with anisotropy ``lambda + (1 - lambda)(1 + cos phi) / 2``
  (people ahead matter more than people behind); weaker between members of one group, who
  walk closer than strangers.
- obstacles and walls: the same exponential from the nearest point of each segment / circle.
- the robot: the same exponential from its bounding circle (people give way to the robot).
- group coherence: members of a group who walk the same way (their desired directions agree)
  are pulled toward the centroid of the others when they drift further than a comfortable
  spread, and adjust their speed to stay level with the group (a member more than a metre
  ahead slows down, one more than a metre behind speeds up): the behaviour that keeps real
  groups together over 30 m, while leaving room for scripted formations such as a line.
Speeds are capped at 1.3 v0, as in Helbing's model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bt_companion.sim.scenario import PersonSpec
from bt_companion.sim.world import ROBOT_RADIUS_M, StaticGeometry


@dataclass(frozen=True)
class SocialForceParams:
    """Model constants; defaults give walking at ~1.1 m/s with realistic spacing."""

    tau_s: float = 0.5
    person_a: float = 2.0
    person_b: float = 0.3
    person_radius_m: float = 0.3  # "social" radius, a little more than the body
    group_repulsion_factor: float = 0.25
    anisotropy: float = 0.35
    obstacle_a: float = 4.0
    obstacle_b: float = 0.2
    robot_a: float = 3.0
    robot_b: float = 0.35
    coherence_k: float = 1.0
    coherence_spread_m: float = 0.7
    speed_match_gain: float = 0.4
    speed_match_tolerance_m: float = 1.0  # scripted formations (a line) may spread this far
    arrive_m: float = 0.3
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
        self.wp_index = np.zeros(n, dtype=int)
        self.wait_until = np.full(n, -1.0)
        self.appears = np.array([s.appears_s for s in specs])
        self.vanishes = np.array([math.inf if s.vanishes_s is None else s.vanishes_s for s in specs])
        self.walk_from = self.appears + np.array([s.start_delay_s for s in specs])
        self.present = np.zeros(n, dtype=bool)
        # Walking-group labels for coherence (changed by events); -1 = walks alone.
        self._labels: dict[str, int] = {}
        self.group_label = np.array([self._label(s.group) for s in specs], dtype=int)
        self._seg = geometry.segments
        self._circ = geometry.circles

    def _label(self, group: str | None) -> int:
        if group is None:
            return -1
        return self._labels.setdefault(group, len(self._labels))

    def set_group(self, pid: int, group: str | None) -> None:
        """Change the walking group a person coheres with (a ``leaves``/``joins`` event)."""
        self.group_label[self.index[pid]] = self._label(group)

    # ------------------------------------------------------------------ goals

    def _desired(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Unit desired directions (n, 2) and desired speeds (n,); advances waypoints."""
        n = len(self.specs)
        e = np.zeros((n, 2))
        v0 = np.zeros(n)
        for i, s in enumerate(self.specs):
            if not self.present[i] or t < self.walk_from[i] or t < self.wait_until[i]:
                continue
            k = self.wp_index[i]
            while k < len(s.path):
                wp = s.path[k]
                d = math.hypot(wp.x - self.pos[i, 0], wp.y - self.pos[i, 1])
                if d > self.p.arrive_m:
                    break
                k += 1
                self.wp_index[i] = k
                if wp.wait_s > 0:
                    self.wait_until[i] = t + wp.wait_s
                    break
            if k >= len(s.path) or t < self.wait_until[i]:
                continue
            wp = s.path[k]
            dx, dy = wp.x - self.pos[i, 0], wp.y - self.pos[i, 1]
            d = math.hypot(dx, dy)
            speed = wp.speed_mps if wp.speed_mps is not None else s.speed_mps
            # slow down over the last metre before a stop, so people do not overshoot it
            last = k == len(s.path) - 1 or wp.wait_s > 0
            e[i] = (dx / d, dy / d)
            v0[i] = speed * min(1.0, d / 1.0) if last else speed
        return e, v0

    # ------------------------------------------------------------------ forces

    def _people_force(self, e: np.ndarray, idx: np.ndarray) -> np.ndarray:
        p = self.p
        pos = self.pos[idx]
        diff = pos[:, None, :] - pos[None, :, :]  # i - j
        dist = np.linalg.norm(diff, axis=2)
        np.fill_diagonal(dist, np.inf)
        n = diff / np.maximum(dist, 1e-6)[:, :, None]
        mag = p.person_a * np.exp((2 * p.person_radius_m - dist) / p.person_b)
        # anisotropy: cos of the angle between i's heading and the direction to j
        heading = self._heading(idx, e)
        cos_phi = -np.einsum("ijk,ik->ij", n, heading)
        mag *= p.anisotropy + (1 - p.anisotropy) * 0.5 * (1 + cos_phi)
        lab = self.group_label[idx]
        same = (lab[:, None] == lab[None, :]) & (lab[:, None] >= 0)
        mag = np.where(same, mag * p.group_repulsion_factor, mag)
        return np.einsum("ij,ijk->ik", mag, n)

    def _heading(self, idx: np.ndarray, e: np.ndarray) -> np.ndarray:
        v = self.vel[idx]
        speed = np.linalg.norm(v, axis=1, keepdims=True)
        fallback = np.stack([np.cos(self.yaw[idx]), np.sin(self.yaw[idx])], axis=1)
        return np.where(speed > 0.1, v / np.maximum(speed, 1e-9), np.where(np.any(e != 0, axis=1, keepdims=True),
                                                                           e, fallback))

    def _static_force(self, pos: np.ndarray) -> np.ndarray:
        p = self.p
        f = np.zeros_like(pos)
        if len(self._seg):
            a, b = self._seg[:, :2], self._seg[:, 2:]
            ab = b - a
            ab2 = np.maximum(np.einsum("sk,sk->s", ab, ab), 1e-12)
            ap = pos[:, None, :] - a[None, :, :]
            s = np.clip(np.einsum("psk,sk->ps", ap, ab) / ab2, 0.0, 1.0)
            near = a[None] + s[:, :, None] * ab[None]
            d_vec = pos[:, None, :] - near
            d = np.maximum(np.linalg.norm(d_vec, axis=2), 1e-6)
            mag = p.obstacle_a * np.exp((p.person_radius_m - d) / p.obstacle_b)
            f += np.einsum("ps,psk->pk", mag / d, d_vec)
        if len(self._circ):
            d_vec = pos[:, None, :] - self._circ[None, :, :2]
            dc = np.maximum(np.linalg.norm(d_vec, axis=2), 1e-6)
            d = np.maximum(dc - self._circ[None, :, 2], 1e-3)
            mag = p.obstacle_a * np.exp((p.person_radius_m - d) / p.obstacle_b)
            f += np.einsum("ps,psk->pk", mag / dc, d_vec)
        return f

    def _robot_force(self, pos: np.ndarray, robot_xy: np.ndarray) -> np.ndarray:
        p = self.p
        d_vec = pos - robot_xy[None, :]
        d = np.maximum(np.linalg.norm(d_vec, axis=1), 1e-6)
        mag = p.robot_a * np.exp((p.person_radius_m + ROBOT_RADIUS_M - d) / p.robot_b)
        return (mag / d)[:, None] * d_vec

    def _coherence(self, idx: np.ndarray, e: np.ndarray, v0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Attraction toward the group's centroid and a speed factor for staying level with it."""
        p = self.p
        f = np.zeros((len(idx), 2))
        factor = np.ones(len(idx))
        lab = self.group_label[idx]
        walking = v0 > 0.05
        for g in np.unique(lab[lab >= 0]):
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
            pos = self.pos[idx[together]]
            total = pos.sum(axis=0)
            others = (total[None, :] - pos) / (len(together) - 1)
            to_c = others - pos
            dist = np.linalg.norm(to_c, axis=1)
            spread = p.coherence_spread_m * math.sqrt(len(together))
            excess = np.maximum(dist - spread, 0.0)
            f[together] = p.coherence_k * (excess / np.maximum(dist, 1e-6))[:, None] * to_c
            ahead = (pos - pos.mean(axis=0)) @ mean_e  # + ahead of the group, - behind
            excess_ahead = np.sign(ahead) * np.maximum(np.abs(ahead) - p.speed_match_tolerance_m, 0.0)
            factor[together] = np.clip(1.0 - p.speed_match_gain * excess_ahead, 0.6, 1.25)
        return f, factor

    # ------------------------------------------------------------------ stepping

    def step(self, t: float, dt: float, robot_xy: np.ndarray) -> None:
        """Advance every present person from time t to t + dt."""
        self.present = (t >= self.appears) & (t < self.vanishes)
        idx = np.nonzero(self.present)[0]
        self.vel[~self.present] = 0.0
        if len(idx) == 0:
            return
        e_all, v0_all = self._desired(t)
        e, v0 = e_all[idx], v0_all[idx]
        coh, factor = self._coherence(idx, e, v0)
        v_des = e * (v0 * factor)[:, None]
        vel = self.vel[idx]
        acc = (v_des - vel) / self.p.tau_s
        if len(idx) > 1:
            acc += self._people_force(e, idx)
        pos = self.pos[idx]
        acc += self._static_force(pos) + self._robot_force(pos, robot_xy) + coh
        still = (v0 <= 0.0) & (np.linalg.norm(vel, axis=1) < 0.05)
        acc[still] *= 0.2  # a standing person shuffles aside, but does not drift
        vel = vel + acc * dt
        vmax = np.maximum(self.p.max_speed_factor * np.array([self.specs[i].speed_mps for i in idx]), 0.3)
        speed = np.linalg.norm(vel, axis=1)
        over = speed > vmax
        vel[over] *= (vmax[over] / speed[over])[:, None]
        self.vel[idx] = vel
        self.pos[idx] = pos + vel * dt
        moving = np.linalg.norm(vel, axis=1) > 0.15
        target = np.arctan2(vel[:, 1], vel[:, 0])
        cur = self.yaw[idx]
        dyaw = (target - cur + math.pi) % (2 * math.pi) - math.pi
        self.yaw[idx] = np.where(moving, cur + np.clip(dyaw, -4.0 * dt, 4.0 * dt), cur)
