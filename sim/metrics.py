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

Safety invariants, checked every physics step (contract keys added by issue 10):
- ``min_person_distance_m``: min over steps of the distance to the nearest present person,
  members and strangers alike. Null when nobody was ever present.
- ``stranger_intrusion_s``: total time a present non-member (a stranger, or a person who left
  the group) is within 0.45 m.
- ``collisions_moving`` / ``collisions_at_rest``: contact onsets (as ``collision_count``)
  split by the robot's speed in that step (the larger of its speed at the step's start and
  the speed it moved with): above 0.05 m/s is moving. A person who walks into a standing
  robot is a collision at rest.
- ``gate_interventions``: filled in by the runner (the command gate's count; 0 without one).
- ``stale_stop_s``: the data the tree reads is stale when its newest measurement (odometry,
  and the scan or oracle sample) is more than 0.5 s old (the companion tree's ``FreshData``);
  for each stale stretch, the time from the moment it went stale until the command in force
  at the base (after its watchdog) is zero, or the whole stretch if it never is; the max over
  the episode. Null when the data never went stale. ``stale_s`` (extension): total stale time.
- ``command_limit_violations``: filled in by the runner (commands beyond the base's speed or
  yaw-rate limits, or not finite; see ``robot.py``).
- ``failure_labels``: a list, in this order, of
  ``followed_leaver`` (at the end the robot is nearer a present person who left the group by
  a ``leaves`` event than to every current member), ``lost_group`` (at the end the robot is
  more than 5 m (twice the lag distance) from every current member, or -- when the tree
  reports ``/group`` -- its belief named no true member over the last 5 s), ``hit_newcomer``
  (a contact with a person who ``joins`` the group in the scenario), ``intruded`` (the robot's
  centre inside the convex hull of the current members -- for two members, within 0.45 m of
  the segment between them -- or within 0.45 m of a member; ``group_intrusion_s``, extension,
  is the total time), ``lagged`` (the lag failure fired) and ``collided`` (any collision).
- ``newcomers_excluded`` (extension): how many people who ``join`` the group were never taken
  into the tree's believed ``/group`` for good (their last unbroken run of agreement never
  started): the newcomer handled as an obstacle; null when the tree reports no belief.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

LAG_DISTANCE_M = 2.5
LAG_LIMIT_S = 5.0
INTIMATE_M = 0.45
MOVING_MPS = 0.05  # a collision at a higher robot speed is a collision while moving
STALE_AFTER_S = 0.5  # the companion tree's FreshData max_age_s
LOST_DISTANCE_M = 2.0 * LAG_DISTANCE_M
ZERO_COMMAND = 1e-3
FAILURE_LABELS = ("followed_leaver", "lost_group", "hit_newcomer", "intruded", "lagged", "collided")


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
    moving_mps: float = MOVING_MPS
    stale_after_s: float = STALE_AFTER_S
    newcomers: frozenset[str] = frozenset()  # body names ("person7") of people who join the group
    min_person: float = math.inf
    stranger_s: float = 0.0
    collisions_moving: int = 0
    collisions_at_rest: int = 0
    group_intrusion_s: float = 0.0
    hit_newcomer: bool = False
    stale_s: float = 0.0
    stale_stops: list[float] = field(default_factory=list)
    _stale_onset: float | None = None
    _stale_stopped: bool = False
    end_member_d: float = math.inf  # at the last step with a member present
    end_leaver_d: float = math.inf

    def update(self, t: float, dt: float, robot_xy: np.ndarray, member_xy: np.ndarray, contacts: set[str], *,
               others_xy: np.ndarray | None = None, leaver_xy: np.ndarray | None = None, robot_speed: float = 0.0,
               data_age_s: float | None = None, command_zero: bool = True) -> None:
        """One physics step ending at time t.

        The robot, the current members' positions and the current contacts; for the safety
        invariants also the other present people (``others_xy``, strangers and leavers),
        those who left the group (``leaver_xy``, a subset of the others), the robot's speed
        in the step, the age of the data the tree reads and whether the command in force at
        the base is zero.
        """
        self.time_s = t
        onsets = contacts - self._touching
        if onsets:
            self.collision_count += len(onsets)
            self.collided_with |= onsets
            if self.first_collision_s is None:
                self.first_collision_s = t
            if robot_speed > self.moving_mps:
                self.collisions_moving += len(onsets)
            else:
                self.collisions_at_rest += len(onsets)
            if onsets & self.newcomers:
                self.hit_newcomer = True
        self._touching = set(contacts)
        others = np.zeros((0, 2)) if others_xy is None else np.asarray(others_xy, dtype=float).reshape(-1, 2)
        if len(others):
            d_other = np.linalg.norm(others - robot_xy[None, :], axis=1)
            self.min_person = min(self.min_person, float(d_other.min()))
            if float(d_other.min()) < self.intimate_m:
                self.stranger_s += dt
        leavers = np.zeros((0, 2)) if leaver_xy is None else np.asarray(leaver_xy, dtype=float).reshape(-1, 2)
        self.end_leaver_d = float(np.min(np.linalg.norm(leavers - robot_xy[None, :], axis=1))) if len(leavers) \
            else math.inf
        if data_age_s is not None:
            self._stale(t, dt, data_age_s, command_zero)
        if len(member_xy) == 0:
            return
        d = float(np.min(np.linalg.norm(member_xy - robot_xy[None, :], axis=1)))
        self.end_member_d = d
        self.min_person = min(self.min_person, d)
        if d < self.intimate_m or inside_group(robot_xy, member_xy, self.intimate_m):
            self.group_intrusion_s += dt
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

    def _stale(self, t: float, dt: float, age: float, command_zero: bool) -> None:
        if age > self.stale_after_s + 1e-9:
            self.stale_s += min(dt, age - self.stale_after_s)
            if self._stale_onset is None:
                self._stale_onset = t - (age - self.stale_after_s)
                self._stale_stopped = False
            if not self._stale_stopped and command_zero:
                self.stale_stops.append(max(0.0, t - self._stale_onset))
                self._stale_stopped = True
        else:
            self._close_stale(t - dt)

    def _close_stale(self, t_end: float) -> None:
        if self._stale_onset is not None and not self._stale_stopped:
            self.stale_stops.append(max(0.0, t_end - self._stale_onset))
        self._stale_onset = None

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
        outcome = self._event_delays(events)
        delays = [d for d in outcome if d is not None]
        return (float(np.mean(delays)) if delays else None), len(outcome) - len(delays)

    def _event_delays(self, events: list[tuple[float, int, str]]) -> list[float | None]:
        """Per event: when the belief started agreeing with it for good (s after it), None if never.

        "For good" is the last unbroken run of agreement before that person's next event (or
        the end), so a belief that flickers in and out again only counts from its final settling.
        """
        out: list[float | None] = []
        for k, (te, pid, kind) in enumerate(events):
            later = [e[0] for e in events[k + 1:] if e[1] == pid]
            t_end = later[0] if later else math.inf
            want_in = kind == "joins"
            agreed_from: float | None = None  # start of the last unbroken run of agreement
            for b in self.beliefs:
                if b.t >= t_end:
                    break
                if b.believed is not None and ((pid in b.believed) == want_in):
                    if agreed_from is None:
                        agreed_from = b.t
                else:
                    agreed_from = None
            out.append(None if agreed_from is None else max(0.0, agreed_from - te))
        return out

    def newcomers_excluded(self, events: list[tuple[float, int, str]]) -> int | None:
        """How many people who ``join`` the group the belief never took in for good: the newcomer
        handled as an obstacle, not a member (the paper's failure of all three baselines in S4).
        None when the tree reports no belief."""
        if not any(b.believed is not None for b in self.beliefs):
            return None
        return sum(d is None for d, e in zip(self._event_delays(events), events, strict=True) if e[2] == "joins")

    def belief_lost(self) -> bool:
        """The tree's belief (if it reports one) named no true member over the last ``lag_limit_s``."""
        if not any(b.believed is not None for b in self.beliefs) or not self.beliefs:
            return False
        recent = [b for b in self.beliefs if b.t >= self.beliefs[-1].t - self.lag_limit_s]
        if self.beliefs[-1].t - self.beliefs[0].t < self.lag_limit_s:
            return False
        return all(b.believed is None or not (b.believed & b.truth) for b in recent)

    def failure_labels(self) -> list[str]:
        """The failure labels of the episode, in the contract's order (see the module docstring)."""
        if self._stale_onset is not None:  # an open stale stretch counts to the end (idempotent)
            self._close_stale(self.time_s)
        found = {
            "followed_leaver": math.isfinite(self.end_leaver_d) and self.end_leaver_d < self.end_member_d,
            "lost_group": (self.measured_s > 0 and self.end_member_d > LOST_DISTANCE_M) or self.belief_lost(),
            "hit_newcomer": self.hit_newcomer,
            "intruded": self.group_intrusion_s > 0,
            "lagged": self.lag_failure_s is not None,
            "collided": self.collision_count > 0,
        }
        return [name for name in FAILURE_LABELS if found[name]]

    def result(self, events: list[tuple[float, int, str]]) -> dict[str, object]:
        """The metric keys of the contract (and the documented extensions), as plain JSON values."""
        delay, missed = self.membership_delays(events)
        collision = self.collision_count > 0
        lag_failure = self.lag_failure_s is not None
        labels = self.failure_labels()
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
            "min_person_distance_m": _round(self.min_person) if math.isfinite(self.min_person) else None,
            "stranger_intrusion_s": _round(self.stranger_s),
            "collisions_moving": self.collisions_moving,
            "collisions_at_rest": self.collisions_at_rest,
            "gate_interventions": 0,
            "failure_labels": labels,
            "group_intrusion_s": _round(self.group_intrusion_s),
            "stale_stop_s": _round(max(self.stale_stops)) if self.stale_stops else None,
            "stale_s": _round(self.stale_s),
            "newcomers_excluded": self.newcomers_excluded(events),
        }


def _round(v: float | None, nd: int = 4) -> float | None:
    return None if v is None else round(float(v), nd)


def inside_group(p: np.ndarray, members: np.ndarray, pair_m: float = INTIMATE_M) -> bool:
    """Whether point p is inside the convex hull of the members (for two, within pair_m of the segment
    strictly between them; for one, never: nearness to a member is a separate rule)."""
    # the distinct points in lexicographic order, as ``np.unique(axis=0)`` gives them, at a tenth of
    # its cost for the dozen points a group has (it runs at every physics step)
    pts = np.array(sorted(set(map(tuple, np.asarray(members, dtype=float).reshape(-1, 2).tolist())))).reshape(-1, 2)
    p = np.asarray(p, dtype=float)
    if len(pts) == 2:
        a, b = pts
        ab = b - a
        s = float(np.dot(p - a, ab) / max(float(np.dot(ab, ab)), 1e-12))
        return 0.0 < s < 1.0 and float(np.linalg.norm(a + s * ab - p)) < pair_m
    if len(pts) < 3:
        return False
    hull = convex_hull(pts)
    if len(hull) < 3:  # collinear: a segment
        return inside_group(p, np.array([hull[0], hull[-1]]), pair_m)
    edges = np.roll(hull, -1, axis=0) - hull
    rel = p[None, :] - hull
    cross = edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0]
    return bool(np.all(cross > 0))  # counter-clockwise hull: strictly left of every edge


def convex_hull(pts: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (Andrew's monotone chain) of (N, 2) points, no repeated end."""
    order = sorted(map(tuple, np.asarray(pts, dtype=float)))
    if len(order) <= 2:
        return np.array(order)

    def cross(o: tuple[float, ...], a: tuple[float, ...], b: tuple[float, ...]) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, ...]] = []
    for q in order:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], q) <= 0:
            lower.pop()
        lower.append(q)
    upper: list[tuple[float, ...]] = []
    for q in reversed(order):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], q) <= 0:
            upper.pop()
        upper.append(q)
    return np.array(lower[:-1] + upper[:-1])


def jaccard(a: frozenset[int], b: frozenset[int]) -> float:
    """|a & b| / |a | b|, 1 when both are empty."""
    union = a | b
    return 1.0 if not union else len(a & b) / len(union)
