"""Multi-person tracker: a constant-velocity Kalman filter per person, global assignment.

Why these choices:

* **Constant velocity** is what people walking together do over a scan period (0.1 s)
  and over the ~1 s a member spends hidden behind another; the white-noise acceleration
  ``accel_std`` lets turns and stops through.
* **Global assignment** (``scipy.optimize.linear_sum_assignment``) on a Mahalanobis cost,
  gated both statistically and by a hard distance, because greedy nearest-neighbour
  swaps IDs exactly where it matters: people walking shoulder to shoulder. Confirmed
  tracks are assigned before tentative ones so a clutter blip cannot steal a person.
* **Birth after ``birth_hits`` hits, death after ``death_timeout_s`` without one.** IDs
  count up from 1 and are never reused, so a new ID always means a new track; group
  reasoning reads an ID switch as someone leaving.
* **Occlusion reasoning.** Beside a group, a LiDAR 0.4 m up sees members behind each
  other for many seconds at a time. A missed track lying in the shadow of a nearer
  detection is *hidden*, not gone: it lives (up to ``occluded_max_s``), and is reported
  at its prediction (for up to ``report_occluded_s``) with a confidence that falls with
  the time unseen, so consumers can tell a belief from a sighting. A person who was
  walking when last seen walks on with the visible people around it (a group moves
  together; its own velocity would carry it out of the shadow); one that stood (a
  standing person, a bin, a box face) stays where it stood, or it would be carried along
  beside the passing group as a ghost. When a person reappears they are re-acquired with
  a gate that grows with the time unseen (``reacquire_*``), from detections no visible
  track explains; a hidden track never takes the detection of the person in front of it
  whom another track follows (``_own_occluders``). Reporting a hidden person for seconds,
  not a minute: in single file through a passage everything behind the first walker is
  "in a shadow", and a duplicate track there would walk on as a ghost for as long.
* A **history window** of filtered positions per track feeds the reasoners' trajectory
  similarity.

Known limit: a member who leaves while hidden, along a path that stays in the shadow,
is reported where the group would have carried them until the shadow clears or
``occluded_max_s`` runs out.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from bt_companion.arrays import finite_rows_mask
from bt_companion.model import Track
from bt_companion.perception.shape import wrap_pi
from bt_companion.settings import check_settings, setting

_BIG = 1e6


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker parameters (seconds, metres, m/s^2)."""

    meas_std_m: float = setting(0.08, "detection position noise", above=0.0)
    accel_std: float = setting(1.5, "white-noise acceleration of a walking person", above=0.0)
    init_speed_std: float = setting(1.0, "prior spread of a new track's velocity", above=0.0)
    gate_m: float = setting(0.7, "hard gate: never associate farther than this", above=0.0)
    gate_chi2: float = setting(13.8, "statistical gate (chi-square, 2 dof, 99.9 %)", above=0.0)
    birth_hits: int = setting(3, "hits before a track is confirmed and reported", minimum=1)
    tentative_max_misses: int = setting(2, "a tentative track dies after this many missed scans", minimum=0)
    death_timeout_s: float = setting(1.8, "a confirmed track dies this long after its last hit", above=0.0)
    report_coast_s: float = setting(1.2, "coasting tracks are reported for this long", minimum=0.0)
    occluded_max_s: float = setting(60.0, "a track hidden behind a nearer person lives this long unseen",
                                    minimum=0.0)
    report_occluded_s: float = setting(6.0, "... and is reported for this long (at its prediction)", minimum=0.0)
    max_pos_std_m: float = setting(0.6, "cap on a coasting track's position spread", above=0.0)
    reacquire_growth_mps: float = setting(0.3, "an unseen track's gate grows this much per second unseen ...",
                                          minimum=0.0)
    reacquire_max_m: float = setting(1.2, "... up to this", minimum=0.0)
    occluder_half_width_m: float = setting(0.25, "shadow cast by a detected person", minimum=0.0)
    neighbour_radius_m: float = setting(1.5, "a hidden track walks with the visible people this close",
                                        minimum=0.0)
    history_s: float = setting(4.0, "trajectory window kept per track", minimum=0.0)
    max_speed_mps: float = setting(3.0, "velocity clamp: nobody in the sim runs faster", above=0.0)
    report_evidence: float = setting(1.5, "log-odds of 'a person' a track needs before it is reported")
    keep_evidence: float = setting(-1.0, "... and a reported track stays reported while above this")
    evidence_cap: float = setting(8.0, "evidence saturates here (either sign): a track can change its mind",
                                  above=0.0)
    evidence_step_max: float = setting(4.0, "the most one scan's shape may say, in log-odds", above=0.0)
    evidence_motion_step: float = setting(0.5, "what walking says a scan (clutter never walks), up to "
                                          "report_evidence + 0.5", minimum=0.0)
    walking_speed_mps: float = setting(0.35, "a track this fast is walking", above=0.0)
    walk_window_s: float = setting(1.0, "... and a hidden track that did not cover walking distance over this "
                                   "much of its last hits stood: it stays put", above=0.0)
    twin_radius_m: float = setting(0.4, "an unseen track this close to one seen now is the same person: merged",
                                   minimum=0.0)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TrackerConfig:
        """Build from a mapping, naming the offending key when one is unknown."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown tracker parameter(s) {unknown}; known: {sorted(known)}")
        return replace(cls(), **values)

    def __post_init__(self) -> None:
        check_settings(self)
        if self.keep_evidence > self.report_evidence:
            raise ValueError(f"tracker keep_evidence ({self.keep_evidence}) must not exceed report_evidence "
                             f"({self.report_evidence})")


def scan_evidence(scores: np.ndarray | None, n: int, cfg: TrackerConfig) -> np.ndarray:
    """Each detection's say on 'a person', in log-odds: logit(score) clipped to the per-scan limit.

    Without scores every detection counts as sure (the tracker's behaviour before
    detectors judged shape): the full per-scan step.
    """
    step = cfg.evidence_step_max
    if scores is None:
        return np.full(n, step)
    p = np.clip(np.asarray(scores, dtype=float).reshape(-1), 1e-6, 1.0 - 1e-6)
    if p.shape[0] != n:
        raise ValueError(f"tracker got {p.shape[0]} scores for {n} detections")
    return np.clip(np.log(p / (1.0 - p)), -step, step)


class _KalmanTrack:
    """State [x, y, vx, vy] and covariance of one person, plus its bookkeeping."""

    def __init__(self, track_id: int, t: float, xy: np.ndarray, cfg: TrackerConfig, evidence: float) -> None:
        self.id = track_id
        self.x = np.array([xy[0], xy[1], 0.0, 0.0])
        self.evidence = 0.0
        self.person = False  # reported as a person: evidence reached report_evidence, not yet below keep
        # filtered positions at the last hits, for whether it was walking when last seen
        self.hit_history: deque[tuple[float, float, float]] = deque([(t, float(xy[0]), float(xy[1]))])
        self.add_evidence(evidence, cfg)
        self.p = np.diag([cfg.meas_std_m**2, cfg.meas_std_m**2, cfg.init_speed_std**2, cfg.init_speed_std**2])
        self.t = t
        self.last_hit_t = t
        self.hits = 1
        self.misses = 0
        self.last_seen_t = t  # last hit, or last scan at which it was judged hidden
        self.occluded = False
        self.confirmed = cfg.birth_hits <= 1
        self.history: deque[tuple[float, float, float]] = deque()
        self.history.append((t, float(xy[0]), float(xy[1])))

    def stood(self, cfg: TrackerConfig) -> bool:
        """Whether it stood still over (about) the last ``walk_window_s`` of its hits.

        Judged from where it was seen, not from the velocity estimate: one jumpy detection
        of a box face swings the velocity past walking speed for a scan, but does not carry
        the box a walking distance over a second. A track seen over less than half the
        window is too young to tell (False): a passer-by first seen a few scans ago walks on.
        """
        t0, x0, y0 = self.hit_history[0]
        t1, x1, y1 = self.hit_history[-1]
        if t1 - t0 < 0.5 * cfg.walk_window_s:
            return False
        return math.hypot(x1 - x0, y1 - y0) < cfg.walking_speed_mps * (t1 - t0)

    def add_evidence(self, llr: float, cfg: TrackerConfig, seen_clearly: bool = True) -> None:
        """Fold one scan's log-odds in (naive Bayes over scans, saturating) and update ``person``.

        Something person-sized that walks is a person whatever its shape looks like in a
        sparse or half-hidden scan (no pole walks): while the track moves at walking
        speed, the evidence also rises by ``evidence_motion_step`` a scan, but only to
        just over the reporting line, so shape evidence against it still counts in full.
        Standing still says nothing either way: people stand too, and they are told from
        clutter by their shape alone. A piece seen mostly through gaps in nearer things
        earns nothing for moving: a stretch of wall or box face seen between walkers' legs
        moves with the gaps, at the walkers' pace. Nor does one whose hits over the last
        ``walk_window_s`` show it standing (``stood``): a static thing whose centre jitters
        from scan to scan swings the velocity estimate past walking speed now and then.
        """
        e = float(np.clip(self.evidence + llr, -cfg.evidence_cap, cfg.evidence_cap))
        ceiling = cfg.report_evidence + 0.5
        if seen_clearly and e < ceiling and math.hypot(self.x[2], self.x[3]) >= cfg.walking_speed_mps \
                and not self.stood(cfg):
            e = min(e + cfg.evidence_motion_step, ceiling)
        self.evidence = e
        if self.evidence >= cfg.report_evidence:
            self.person = True
        elif self.evidence < cfg.keep_evidence:
            self.person = False

    def predict(self, t: float, cfg: TrackerConfig) -> None:
        dt = t - self.t
        if dt <= 0:
            return
        f = np.eye(4)
        f[0, 2] = f[1, 3] = dt
        q = cfg.accel_std**2
        dt2, dt3, dt4 = dt * dt, dt**3, dt**4
        qm = q * np.array([
            [dt4 / 4, 0, dt3 / 2, 0],
            [0, dt4 / 4, 0, dt3 / 2],
            [dt3 / 2, 0, dt2, 0],
            [0, dt3 / 2, 0, dt2],
        ])
        self.x = f @ self.x
        self.p = f @ self.p @ f.T + qm
        self.t = t
        # Bound the spread of a long-unseen track (D P D with D diagonal keeps P positive
        # definite): past the hard gate a wider Gaussian only inflates its log-det cost.
        for i, limit in ((0, cfg.max_pos_std_m), (1, cfg.max_pos_std_m), (2, cfg.init_speed_std),
                         (3, cfg.init_speed_std)):
            if self.p[i, i] > limit * limit:
                k = limit / math.sqrt(self.p[i, i])
                self.p[i, :] *= k
                self.p[:, i] *= k

    def innovation(self, z: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
        s = self.p[:2, :2] + r * np.eye(2)
        return z - self.x[:2], s

    def update(self, z: np.ndarray, cfg: TrackerConfig) -> None:
        r = cfg.meas_std_m**2
        y, s = self.innovation(z, r)
        det = s[0, 0] * s[1, 1] - s[0, 1] * s[1, 0]  # a 2x2 inverse in closed form: linalg.inv costs 10x
        s_inv = np.array([[s[1, 1], -s[0, 1]], [-s[1, 0], s[0, 0]]]) / det
        k = self.p[:, :2] @ s_inv
        self.x = self.x + k @ y
        self.p = self._joseph(k, r)
        speed = math.hypot(self.x[2], self.x[3])
        if speed > cfg.max_speed_mps:
            self.x[2:] *= cfg.max_speed_mps / speed
        self.hits += 1
        self.misses = 0
        self.last_hit_t = self.t
        self.last_seen_t = self.t
        self.occluded = False
        if self.hits >= cfg.birth_hits:
            self.confirmed = True
        self.hit_history.append((self.t, float(self.x[0]), float(self.x[1])))
        # keep just enough hits to span the window: a track seen now and then is judged on
        # where it was seen over the last second or more, not on the last two scans
        while len(self.hit_history) > 2 and self.hit_history[1][0] <= self.t - cfg.walk_window_s:
            self.hit_history.popleft()

    def _joseph(self, k: np.ndarray, r: float) -> np.ndarray:
        """Joseph-form covariance update: stays symmetric positive definite over long runs."""
        a = np.eye(4)
        a[:, :2] -= k  # I - K H, with H picking the position
        return a @ self.p @ a.T + r * (k @ k.T)


class PeopleTracker:
    """Tracks people across scans; ``step(t, positions)`` returns the reported Tracks."""

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        self._tracks: list[_KalmanTrack] = []
        self._next_id = 1
        self._t: float | None = None

    @property
    def time(self) -> float | None:
        """Time of the last processed scan, or None before the first."""
        return self._t

    def reset(self) -> None:
        """Forget every track (IDs still never repeat)."""
        self._tracks.clear()
        self._t = None

    def step(self, t: float, detections: np.ndarray, sensor_xy: np.ndarray | None = None,
             scores: np.ndarray | None = None, hidden: np.ndarray | None = None) -> tuple[Track, ...]:
        """Fold in one scan's detections (M, 2) in odom at time ``t``; return reported tracks.

        ``scores`` (M,) are the detector's per-scan probabilities that each detection is a
        person (from its shape alone). A track sums their log-odds over its scans and is
        reported only once the sum says 'person' (``report_evidence``), until it says
        otherwise (``keep_evidence``): a pole is ambiguous in any one sparse scan, but
        not over twenty, and a person who stands still is still shaped like one. Without
        scores every detection is taken as a person.

        With ``sensor_xy`` (the sensor's position in odom) a confirmed track that is not
        seen but lies in the shadow of a nearer detection is judged hidden rather than
        gone: it keeps its ID for up to ``occluded_max_s`` and walks with the visible
        people next to it, so a member walking behind another for seconds is not reborn
        under a new ID (which downstream reads as someone leaving and a stranger joining).

        Scans must come in time order; a scan older than the previous one is refused,
        because running the filter backwards silently corrupts every velocity.
        """
        cfg = self.config
        z = np.asarray(detections, dtype=float).reshape(-1, 2)
        llr = scan_evidence(scores, z.shape[0], cfg)
        seen_clearly = np.ones(z.shape[0], dtype=bool) if hidden is None else ~np.asarray(hidden, dtype=bool)
        if seen_clearly.shape[0] != z.shape[0]:
            raise ValueError(f"tracker got {seen_clearly.shape[0]} hidden flags for {z.shape[0]} detections")
        finite = finite_rows_mask(z)
        z, llr, seen_clearly = z[finite], llr[finite], seen_clearly[finite]
        if self._t is not None and t < self._t:
            raise ValueError(f"scan time {t:.3f} s is older than the previous scan {self._t:.3f} s")
        self._t = t
        for tr in self._tracks:
            tr.predict(t, cfg)
        unmatched = np.ones(z.shape[0], dtype=bool)
        confirmed = [tr for tr in self._tracks if tr.confirmed]
        tentative = [tr for tr in self._tracks if not tr.confirmed]
        hit: set[int] = set()
        for stage in ("confirmed", "reacquire", "tentative"):
            free = np.flatnonzero(unmatched)
            if stage == "confirmed":
                group = confirmed
            elif stage == "reacquire":  # unseen people get a wider gate for what nobody else took
                group = [tr for tr in confirmed if tr.id not in hit and tr.person]
            else:
                group = tentative
            if not group or free.size == 0:
                continue
            zs = z[free]
            blocked = self._own_occluders(group, zs, sensor_xy)
            pairs = self._reacquire(group, zs, t, blocked) if stage == "reacquire" else self._assign(group, zs, blocked)
            for ti, di in pairs:
                tr = group[ti]
                tr.update(z[free[di]], cfg)
                tr.add_evidence(float(llr[free[di]]), cfg, seen_clearly=bool(seen_clearly[free[di]]))
                unmatched[free[di]] = False
                hit.add(tr.id)
        for tr in self._tracks:
            if tr.id not in hit:
                tr.misses += 1
        if sensor_xy is not None:
            self._mark_hidden([tr for tr in confirmed if tr.id not in hit],
                              [tr for tr in confirmed if tr.id in hit], z, np.asarray(sensor_xy, dtype=float), t)
        self._merge_twins(hit)
        self._tracks = [tr for tr in self._tracks if self._alive(tr, t)]
        for zi in np.flatnonzero(unmatched):
            self._tracks.append(_KalmanTrack(self._next_id, t, z[zi], cfg, float(llr[zi])))
            self._next_id += 1
        for tr in self._tracks:
            tr.history.append((t, float(tr.x[0]), float(tr.x[1])))
            while tr.history and tr.history[0][0] < t - cfg.history_s:
                tr.history.popleft()
        return self.tracks()

    def _merge_twins(self, hit: set[int]) -> None:
        """One person, one track: an unseen confirmed track within ``twin_radius_m`` of one seen now merges.

        Two bodies cannot stand that close, so the pair is one person whose detections a
        younger track took over (a partly hidden body split, or the old prediction ran
        ahead); left alone, the unseen one would coast on as a hidden ghost beside them.
        The older ID survives, with the state of the track that is seen.
        """
        cfg = self.config
        seen = [tr for tr in self._tracks if tr.confirmed and tr.id in hit]
        gone: set[int] = set()
        for old in [tr for tr in self._tracks if tr.confirmed and tr.id not in hit]:
            twins = [tr for tr in seen if tr.id not in gone
                     and math.hypot(tr.x[0] - old.x[0], tr.x[1] - old.x[1]) < cfg.twin_radius_m]
            if not twins:
                continue
            new = min(twins, key=lambda tr: math.hypot(tr.x[0] - old.x[0], tr.x[1] - old.x[1]))
            if new.id < old.id:  # the seen one is the elder: the unseen twin just goes
                gone.add(old.id)
                continue
            old.x, old.p = new.x.copy(), new.p.copy()
            old.last_hit_t, old.last_seen_t, old.misses, old.occluded = new.last_hit_t, new.last_seen_t, 0, False
            old.hits += new.hits
            old.evidence, old.person = max(old.evidence, new.evidence), old.person or new.person
            gone.add(new.id)
            hit.add(old.id)
        if gone:
            self._tracks = [tr for tr in self._tracks if tr.id not in gone]

    def tracks(self) -> tuple[Track, ...]:
        """Confirmed tracks hit recently enough to report, as immutable model Tracks."""
        cfg = self.config
        if self._t is None:
            return ()
        out = []
        for tr in self._tracks:
            if not (tr.confirmed and tr.person):
                continue
            coast = self._t - tr.last_hit_t
            limit = cfg.report_occluded_s if tr.occluded else cfg.report_coast_s
            if coast > limit:
                continue
            horizon = cfg.occluded_max_s if tr.occluded else cfg.death_timeout_s
            conf = 1.0 if coast <= 0 else max(0.05, 1.0 - coast / horizon)
            out.append(Track(
                id=tr.id, t=self._t, x=float(tr.x[0]), y=float(tr.x[1]),
                vx=float(tr.x[2]), vy=float(tr.x[3]),
                history=np.array(tr.history, dtype=float).reshape(-1, 3), confidence=conf,
            ))
        return tuple(out)

    def _alive(self, tr: _KalmanTrack, t: float) -> bool:
        cfg = self.config
        if tr.confirmed:
            return t - tr.last_seen_t <= cfg.death_timeout_s and t - tr.last_hit_t <= cfg.occluded_max_s
        return tr.misses <= cfg.tentative_max_misses

    def _mark_hidden(self, missed: list[_KalmanTrack], seen: list[_KalmanTrack], z: np.ndarray,
                     sensor_xy: np.ndarray, t: float) -> None:
        """Judge each missed confirmed track hidden (in a nearer detection's shadow) or not."""
        cfg = self.config
        if not missed:
            return
        if z.shape[0]:
            rel = z - sensor_xy
            rng = np.hypot(rel[:, 0], rel[:, 1])
            bearing = np.arctan2(rel[:, 1], rel[:, 0])
            shadow = np.arctan2(cfg.occluder_half_width_m, np.maximum(rng, 1e-3))
        seen_xy = np.array([tr.x[:2] for tr in seen]).reshape(-1, 2)
        seen_v = np.array([tr.x[2:] for tr in seen]).reshape(-1, 2)
        for tr in missed:
            tr.occluded = False
            if t - tr.last_hit_t > cfg.occluded_max_s or z.shape[0] == 0:
                continue
            d = tr.x[:2] - sensor_xy
            r_t = math.hypot(d[0], d[1])
            b_t = math.atan2(d[1], d[0])
            half_t = math.atan2(0.5 * cfg.occluder_half_width_m, max(r_t, 1e-3))
            gap = np.abs(np.angle(np.exp(1j * (bearing - b_t))))
            if not np.any((rng < r_t - 0.15) & (gap < shadow + half_t)):
                continue
            tr.occluded = True
            tr.last_seen_t = t
            if tr.stood(cfg):
                # it stood when last seen (a standing person, a bin, a box face): it stays where it
                # was; walking it with the passing group would carry a ghost along beside them
                tr.x[2:] = 0.0
                continue
            if not tr.person:
                continue  # not (yet) a person: its own motion, not the group's
            if seen_xy.shape[0]:
                close = np.hypot(*(seen_xy - tr.x[:2]).T) < cfg.neighbour_radius_m
                if close.any():  # people walk with their group: borrow its velocity
                    tr.x[2:] = 0.5 * tr.x[2:] + 0.5 * seen_v[close].mean(axis=0)

    def _own_occluders(self, group: list[_KalmanTrack], z: np.ndarray, sensor_xy: np.ndarray | None
                       ) -> np.ndarray | None:
        """(T, M) mask: detection m is the occluder of hidden person t, and another track's.

        A person judged hidden at the last scan is behind a nearer detection, and that
        detection is the person casting the shadow. A hidden member whose prediction has
        drifted onto the one in front (a coasting track's gate is wide) would otherwise take
        their detection, and the front person's own track, now unseen beside it, would be
        merged away: one ID switch and one person lost. Only a detection in front of the
        hidden track, in its shadow, that is the nearest detection to a track seen at the last
        scan (and within ``gate_m`` of it) is kept from it: a lone detection in front of a hidden track is the hidden
        person, whose prediction ran ahead while they slowed.
        """
        if sensor_xy is None or z.shape[0] == 0 or not any(tr.occluded and tr.person for tr in group):
            return None
        cfg = self.config
        seen = [tr for tr in self._tracks if tr.confirmed and tr.misses == 0]
        if not seen:
            return None
        seen_xy = np.array([tr.x[:2] for tr in seen])
        dist = np.hypot(seen_xy[:, None, 0] - z[None, :, 0], seen_xy[:, None, 1] - z[None, :, 1])
        # a seen track claims the detection nearest to it, if within the gate
        reach = (dist <= cfg.gate_m) & (dist == dist.min(axis=1, keepdims=True))
        rel = z - sensor_xy
        rng = np.hypot(rel[:, 0], rel[:, 1])
        bearing = np.arctan2(rel[:, 1], rel[:, 0])
        shadow = np.arctan2(cfg.occluder_half_width_m, np.maximum(rng, 1e-3))
        blocked = np.zeros((len(group), z.shape[0]), dtype=bool)
        for i, tr in enumerate(group):
            if not (tr.occluded and tr.person):
                continue
            d = tr.x[:2] - sensor_xy
            r_t = math.hypot(d[0], d[1])
            gap = np.abs(wrap_pi(bearing - math.atan2(d[1], d[0])))
            others = [k for k, o in enumerate(seen) if o is not tr]
            claimed = reach[others].any(axis=0) if others else np.zeros(z.shape[0], dtype=bool)
            blocked[i] = (rng < r_t - 0.15) & (gap < shadow) & claimed
        return blocked if blocked.any() else None

    def _reacquire(self, group: list[_KalmanTrack], z: np.ndarray, t: float, blocked: np.ndarray | None = None
                   ) -> list[tuple[int, int]]:
        """Match unseen tracks to detections nobody claimed, within a gate that grows while unseen.

        A member hidden for seconds is predicted walking with the group, but people change
        pace while out of sight; when they reappear farther from the prediction than the
        normal gate, this gives them back their own ID instead of a new one (which the
        group reasoner would read as a member lost and a stranger come).
        """
        cfg = self.config
        gates = np.array([min(cfg.reacquire_max_m, cfg.gate_m + cfg.reacquire_growth_mps * (t - tr.last_hit_t))
                          for tr in group])
        pos = np.array([tr.x[:2] for tr in group])
        d = np.linalg.norm(pos[:, None, :] - z[None, :, :], axis=2)
        ok = d <= gates[:, None]
        if blocked is not None:
            ok &= ~blocked
        if not ok.any():
            return []
        rows, cols = linear_sum_assignment(np.where(ok, d, _BIG))
        return [(int(i), int(j)) for i, j in zip(rows, cols, strict=True) if ok[i, j]]

    def _assign(self, group: list[_KalmanTrack], z: np.ndarray, blocked: np.ndarray | None = None
                ) -> list[tuple[int, int]]:
        """Pairs (track index, detection index) of the gated minimum-cost assignment."""
        cfg = self.config
        r = cfg.meas_std_m**2
        # 2x2 innovation covariances of all tracks at once, inverted in closed form
        s = np.array([tr.p[:2, :2] for tr in group]) + r * np.eye(2)
        det = s[:, 0, 0] * s[:, 1, 1] - s[:, 0, 1] * s[:, 1, 0]
        s_inv = np.stack([np.stack([s[:, 1, 1], -s[:, 0, 1]], axis=1), np.stack([-s[:, 1, 0], s[:, 0, 0]], axis=1)],
                         axis=1) / det[:, None, None]
        d = z[None, :, :] - np.array([tr.x[:2] for tr in group])[:, None, :]  # (T, M, 2)
        m2 = np.einsum("tmi,tij,tmj->tm", d, s_inv, d)
        eu = np.sqrt((d * d).sum(axis=2))
        ok = (m2 <= cfg.gate_chi2) & (eu <= cfg.gate_m)
        if blocked is not None:
            ok &= ~blocked
        # Mahalanobis plus log-det: a coasting track with a wide gate does not win
        # a detection that a well-localised neighbour explains better.
        cost = np.where(ok, m2 + np.log(np.maximum(det, 1e-12))[:, None], _BIG)
        if not np.any(cost < _BIG):
            return []
        finite = cost < _BIG
        shifted = np.where(finite, cost - cost[finite].min(), _BIG)
        rows, cols = linear_sum_assignment(shifted)
        return [(int(i), int(j)) for i, j in zip(rows, cols, strict=True) if finite[i, j]]


__all__ = ["PeopleTracker", "TrackerConfig", "scan_evidence"]
