"""The ``oracle`` perception mode: noisy ground-truth tracks and obstacle points, for fast sweeps.

It stands in for LiDAR detection + tracking when an experiment is about reasoning or control,
not perception. It behaves like a 10 Hz tracker with perfect data association: each person
present and within range gets a track with their true ID; positions are sampled at
``rate_hz`` with Gaussian noise (drawn once per sample, so a track's history does not
re-jitter between reads), velocities are the true velocity plus noise, and ``history`` holds
the (t, x, y) samples of the last ``history_s`` seconds. Occlusion is not modelled: a person
hidden behind another is still tracked (the LiDAR mode is the honest one for that).
Everything is reported in the odom frame, i.e. moved by the current odom-world offset when
odometry drifts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bt_companion.model import Track


@dataclass(frozen=True)
class OracleConfig:
    """Noise and history of the oracle tracker."""

    position_noise_m: float = 0.05
    velocity_noise_mps: float = 0.05
    history_s: float = 3.2
    rate_hz: float = 10.0
    range_m: float = 40.0


class OracleTracker:
    """Keeps the noisy samples in ring arrays; ``tracks()`` builds what a tracker would report now."""

    def __init__(self, ids: list[int], config: OracleConfig, rng: np.random.Generator) -> None:
        self.ids = ids
        self.config = config
        self.rng = rng
        self._k = int(math.ceil(config.history_s * config.rate_hz)) + 1
        n = len(ids)
        self._t = np.full(self._k, -np.inf)
        self._pos = np.zeros((self._k, n, 2))
        self._present = np.zeros((self._k, n), dtype=bool)
        self._vel = np.zeros((n, 2))
        self._count = 0
        self._cache: tuple[tuple[int, bytes], tuple[Track, ...]] | None = None

    def sample(self, t: float, pos: np.ndarray, vel: np.ndarray, present: np.ndarray) -> None:
        """Record one noisy sample of everyone (world frame) at time t."""
        n = len(self.ids)
        cfg = self.config
        slot = self._count % self._k
        self._t[slot] = t
        self._pos[slot] = pos + self.rng.normal(0.0, cfg.position_noise_m, size=(n, 2))
        self._present[slot] = present
        self._vel = vel + self.rng.normal(0.0, cfg.velocity_noise_mps, size=(n, 2))
        self._count += 1

    def tracks(self, rot: np.ndarray, trans: np.ndarray, robot_world_xy: np.ndarray) -> tuple[Track, ...]:
        """Tracks of the latest sample, in odom (``rot``, ``trans`` map world to odom)."""
        if self._count == 0:
            return ()
        key = (self._count, rot.tobytes() + trans.tobytes() + robot_world_xy.tobytes())
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        m = min(self._count, self._k)
        order = (np.arange(self._count - m, self._count)) % self._k  # oldest first
        times = self._t[order]
        pos = self._pos[order]  # (m, n, 2)
        present = self._present[order]
        now_pos = pos[-1]
        in_range = np.linalg.norm(now_pos - robot_world_xy[None, :], axis=1) <= self.config.range_m
        # first sample of the unbroken run of presence that reaches the latest sample
        absent_rows = np.where(~present, np.arange(m)[:, None], -1)
        first = absent_rows.max(axis=0) + 1
        odom = pos @ rot.T + trans
        vel = self._vel @ rot.T
        t_now = float(times[-1])
        out = []
        for i in np.nonzero(present[-1] & in_range)[0]:
            k = first[i]
            history = np.column_stack([times[k:], odom[k:, i]])
            out.append(Track(id=self.ids[i], t=t_now, x=float(odom[-1, i, 0]), y=float(odom[-1, i, 1]),
                             vx=float(vel[i, 0]), vy=float(vel[i, 1]), history=history, confidence=1.0))
        result = tuple(out)
        self._cache = (key, result)
        return result
