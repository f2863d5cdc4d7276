"""Episode metrics (docs/ARCHITECTURE.md, "Formats and contracts": Metrics), computed from ground truth.

Definitions as implemented (distances are centre to centre, robot base centre to a person's
centre, in the world frame; every time integral is over the physics steps, each step weighted
by its length):
- ``collision``: any contact of the robot's body with a person, a wall or an obstacle (exact
  convex tests by pybullet every physics step). ``collision_count`` (extension) counts contact
  onsets; ``first_collision_s`` (extension) is the time of the first.
- distance d(t) = distance to the nearest *current* companion member: a person whose
  ground-truth group (scenario ``group`` as changed by ``events``) is ``companion`` and who is
  present. Steps with no current member present are skipped by every distance metric.
- ``lag_max_s``: the longest continuous time with d > 2.5 m. The lag failure fires when a run
  exceeds 5 s (``lag_failure_s``, extension: when it fired, or null).
- ``success``: no collision and no lag failure.
- ``comfortable_distance_m``: time-mean of d. ``min_member_distance_m``: min of d.
- ``intimate_intrusion_s``: total time with d < 0.45 m.
- ``group_id_accuracy``: time-mean over ticks of the Jaccard index between the believed
  companion group (blackboard ``/group``, mapped to ground-truth IDs) and the true current
  members; ticks before the tree's first belief count as 0 (a belief that comes late is
  wrong meanwhile); null when the tree never writes ``/group``.
- ``membership_change_delay_s``: for each event, the time from the event until the belief
  agrees with the truth about that person (in the group after ``joins``, out of it after
  ``leaves``) and keeps agreeing until that person's next event or the end (0 when it already
  agreed at the event); the mean over events. Null without events or without ``/group``;
  events never picked up count in ``membership_changes_missed`` (extension) instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

LAG_DISTANCE_M = 2.5
LAG_LIMIT_S = 5.0
INTIMATE_M = 0.45


@dataclass
class _Belief:
    t: float
    believed: frozenset[int] | None
    truth: frozenset[int]


@dataclass
class EpisodeMetrics:
    """Accumulates ground-truth metrics step by step; ``result()`` gives the contract's keys."""

    lag_distance_m: float = LAG_DISTANCE_M
    lag_limit_s: float = LAG_LIMIT_S
    intimate_m: float = INTIMATE_M
    time_s: float = 0.0
    measured_s: float = 0.0
    dist_integral: float = 0.0
    min_dist: float = math.inf
    intimate_s: float = 0.0
    lag_run_s: float = 0.0
    lag_max_s: float = 0.0
    lag_failure_s: float | None = None
    collision_count: int = 0
    first_collision_s: float | None = None
    collided_with: set[str] = field(default_factory=set)
    _touching: set[str] = field(default_factory=set)
    beliefs: list[_Belief] = field(default_factory=list)

    def update(self, t: float, dt: float, robot_xy: np.ndarray, member_xy: np.ndarray, contacts: set[str]) -> None:
        """One physics step ending at time t: the robot, the current members' positions, current contacts."""
        self.time_s = t
        onsets = contacts - self._touching
        if onsets:
            self.collision_count += len(onsets)
            self.collided_with |= onsets
            if self.first_collision_s is None:
                self.first_collision_s = t
        self._touching = set(contacts)
        if len(member_xy) == 0:
            return
        d = float(np.min(np.linalg.norm(member_xy - robot_xy[None, :], axis=1)))
        self.measured_s += dt
        self.dist_integral += d * dt
        self.min_dist = min(self.min_dist, d)
        if d < self.intimate_m:
            self.intimate_s += dt
        if d > self.lag_distance_m:
            self.lag_run_s += dt
            self.lag_max_s = max(self.lag_max_s, self.lag_run_s)
            if self.lag_failure_s is None and self.lag_run_s > self.lag_limit_s + 1e-9:
                self.lag_failure_s = t
        else:
            self.lag_run_s = 0.0

    def add_belief(self, t: float, believed: frozenset[int] | None, truth: frozenset[int]) -> None:
        """One tick's believed companion group (ground-truth IDs, or None if none yet) and the truth."""
        self.beliefs.append(_Belief(t, believed, truth))

    # ------------------------------------------------------------------ results

    def group_accuracy(self) -> float | None:
        if not any(b.believed is not None for b in self.beliefs):
            return None
        scores = []
        for b in self.beliefs:
            if b.believed is None:
                scores.append(0.0)
                continue
            scores.append(jaccard(b.believed, b.truth))
        return float(np.mean(scores))

    def membership_delays(self, events: list[tuple[float, int, str]]) -> tuple[float | None, int]:
        """Mean delay over ``events`` (t, person, kind) and how many were never picked up."""
        if not events or not any(b.believed is not None for b in self.beliefs):
            return None, 0
        delays: list[float] = []
        missed = 0
        for k, (te, pid, kind) in enumerate(events):
            later = [e[0] for e in events[k + 1:] if e[1] == pid]
            t_end = later[0] if later else math.inf
            want_in = kind == "joins"
            window = [b for b in self.beliefs if b.t < t_end]
            agreed_from: float | None = None  # start of the last unbroken run of agreement
            for b in window:
                if b.believed is not None and ((pid in b.believed) == want_in):
                    if agreed_from is None:
                        agreed_from = b.t
                else:
                    agreed_from = None
            if agreed_from is None:
                missed += 1
            else:
                delays.append(max(0.0, agreed_from - te))
        return (float(np.mean(delays)) if delays else None), missed

    def result(self, events: list[tuple[float, int, str]]) -> dict[str, object]:
        """The metric keys of the contract (and the documented extensions), as plain JSON values."""
        delay, missed = self.membership_delays(events)
        collision = self.collision_count > 0
        lag_failure = self.lag_failure_s is not None
        return {
            "success": (not collision) and (not lag_failure),
            "collision": collision,
            "comfortable_distance_m": _round(self.dist_integral / self.measured_s) if self.measured_s > 0 else None,
            "min_member_distance_m": _round(self.min_dist) if math.isfinite(self.min_dist) else None,
            "intimate_intrusion_s": _round(self.intimate_s),
            "lag_max_s": _round(self.lag_max_s),
            "group_id_accuracy": _round(self.group_accuracy()),
            "membership_change_delay_s": _round(delay),
            "membership_changes_missed": missed,
            "lag_failure_s": _round(self.lag_failure_s),
            "collision_count": self.collision_count,
            "first_collision_s": _round(self.first_collision_s),
            "collided_with": sorted(self.collided_with),
        }


def _round(v: float | None, nd: int = 4) -> float | None:
    return None if v is None else round(float(v), nd)


def jaccard(a: frozenset[int], b: frozenset[int]) -> float:
    """|a & b| / |a | b|, 1 when both are empty."""
    union = a | b
    return 1.0 if not union else len(a & b) / len(union)
