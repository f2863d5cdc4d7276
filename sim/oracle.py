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
from collections import deque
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
    """Keeps the noisy samples; ``tracks()`` builds what a tracker would report now."""

    def __init__(self, ids: list[int], config: OracleConfig, rng: np.random.Generator) -> None:
        self.ids = ids
        self.config = config
        self.rng = rng
        maxlen = int(math.ceil(config.history_s * config.rate_hz)) + 1
        self._samples: deque[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = deque(maxlen=maxlen)

    def sample(self, t: float, pos: np.ndarray, vel: np.ndarray, present: np.ndarray) -> None:
        """Record one noisy sample of everyone (world frame) at time t."""
        n = len(self.ids)
        cfg = self.config
        noisy = pos + self.rng.normal(0.0, cfg.position_noise_m, size=(n, 2))
        nvel = vel + self.rng.normal(0.0, cfg.velocity_noise_mps, size=(n, 2))
        self._samples.append((t, noisy, nvel, present.copy()))

    def tracks(self, rot: np.ndarray, trans: np.ndarray, robot_world_xy: np.ndarray) -> tuple[Track, ...]:
        """Tracks of the latest sample, in odom (``rot``, ``trans`` map world to odom)."""
        if not self._samples:
            return ()
        t, pos, vel, present = self._samples[-1]
        in_range = np.linalg.norm(pos - robot_world_xy[None, :], axis=1) <= self.config.range_m
        samples = list(self._samples)
        times = np.array([s[0] for s in samples])
        all_pos = np.stack([s[1] for s in samples])  # (K, n, 2)
        all_present = np.stack([s[3] for s in samples])  # (K, n)
        out = []
        for i, pid in enumerate(self.ids):
            if not (present[i] and in_range[i]):
                continue
            # the contiguous run of samples up to now in which the person was present
            k = len(samples) - 1
            while k > 0 and all_present[k - 1, i]:
                k -= 1
            hist_xy = all_pos[k:, i] @ rot.T + trans
            history = np.column_stack([times[k:], hist_xy])
            p = pos[i] @ rot.T + trans
            v = rot @ vel[i]
            out.append(Track(id=pid, t=float(t), x=float(p[0]), y=float(p[1]), vx=float(v[0]), vy=float(v[1]),
                             history=history, confidence=1.0))
        return tuple(out)
