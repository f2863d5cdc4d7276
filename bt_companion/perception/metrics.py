"""Scoring tracks against ground truth: precision, recall, RMSE, ID switches, fragmentation.

Per scan, every reported track is matched to every present ground-truth person by a
minimum-cost assignment on distance with a hard gate (``gate_m``, 0.5 m by default), as
CLEAR-MOT does. Matching runs over everyone, and only the counting is limited to the
range of interest (``range_m`` around the sensor): a track at 7.9 m that matches a person
at 8.1 m is neither a false positive nor a miss.

* precision = matched tracks in range / tracks in range
* recall    = matched people in range / people in range
* RMSE      = root mean square distance of the matched pairs in range
* ID switch: a person matched to a different track ID than the last one it was matched to
* fragmentation: a person's match is interrupted (matched, then unmatched while in range,
  then matched again)

Two times per scan are kept, because they answer different questions: ``latency_ms`` is
the whole of ``PeoplePerception.process`` (sensor-to-odom transform, detection, tracking:
what DetectPeople costs a tick), ``detector_ms`` the detector's ``detect`` call alone (what
differs between detectors run on the same scans).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment


def gated_assignment(a_xy: np.ndarray, b_xy: np.ndarray, gate_m: float) -> list[tuple[int, int, float]]:
    """Minimum-cost one-to-one pairs (i, j, distance) of points a and b no farther apart than ``gate_m``."""
    if a_xy.shape[0] == 0 or b_xy.shape[0] == 0:
        return []
    d = np.linalg.norm(a_xy[:, None, :] - b_xy[None, :, :], axis=2)
    rows, cols = linear_sum_assignment(np.where(d <= gate_m, d, 1e6))
    return [(int(r), int(c), float(d[r, c])) for r, c in zip(rows, cols, strict=True) if d[r, c] <= gate_m]


@dataclass
class _PersonState:
    last_track: int | None = None
    matched_before: bool = False
    interrupted: bool = False


@dataclass
class TrackingScore:
    """Accumulates one episode; ``summary()`` gives the numbers."""

    range_m: float = 8.0
    gate_m: float = 0.5
    scans: int = 0
    tracks_in_range: int = 0
    tracks_matched: int = 0
    people_in_range: int = 0
    people_matched: int = 0
    sq_error_sum: float = 0.0
    id_switches: int = 0
    fragmentations: int = 0
    latencies_ms: list[float] = field(default_factory=list)
    detector_ms: list[float] = field(default_factory=list)
    _people: dict[int, _PersonState] = field(default_factory=dict)

    def add(
        self,
        track_ids: np.ndarray,
        track_xy: np.ndarray,
        truth_ids: np.ndarray,
        truth_xy: np.ndarray,
        origin_xy: np.ndarray,
        latency_ms: float | None = None,
        detector_ms: float | None = None,
    ) -> None:
        """Score one scan; tracks and truth in the same frame, ``origin_xy`` the sensor there."""
        track_xy = np.asarray(track_xy, dtype=float).reshape(-1, 2)
        truth_xy = np.asarray(truth_xy, dtype=float).reshape(-1, 2)
        track_ids = np.asarray(track_ids).reshape(-1)
        truth_ids = np.asarray(truth_ids).reshape(-1)
        self.scans += 1
        if latency_ms is not None:
            self.latencies_ms.append(float(latency_ms))
        if detector_ms is not None:
            self.detector_ms.append(float(detector_ms))
        t_in = np.linalg.norm(track_xy - origin_xy, axis=1) <= self.range_m
        g_in = np.linalg.norm(truth_xy - origin_xy, axis=1) <= self.range_m
        match_of_truth = np.full(truth_xy.shape[0], -1)
        track_matched = np.zeros(track_xy.shape[0], dtype=bool)
        for r, c, _ in gated_assignment(truth_xy, track_xy, self.gate_m):
            match_of_truth[r] = c
            track_matched[c] = True
        self.tracks_in_range += int(t_in.sum())
        self.tracks_matched += int((t_in & track_matched).sum())
        self.people_in_range += int(g_in.sum())
        for i, pid in enumerate(truth_ids.tolist()):
            if not g_in[i]:
                continue
            st = self._people.setdefault(int(pid), _PersonState())
            c = match_of_truth[i]
            if c < 0:
                if st.matched_before:
                    st.interrupted = True
                continue
            self.people_matched += 1
            self.sq_error_sum += float(((truth_xy[i] - track_xy[c]) ** 2).sum())
            tid = int(track_ids[c])
            if st.last_track is not None and tid != st.last_track:
                self.id_switches += 1
            if st.interrupted:
                self.fragmentations += 1
                st.interrupted = False
            st.last_track = tid
            st.matched_before = True

    def summary(self) -> dict[str, float | int | None]:
        """The episode's numbers (None where there was nothing to measure)."""
        return {
            "scans": self.scans,
            "precision": _ratio(self.tracks_matched, self.tracks_in_range),
            "recall": _ratio(self.people_matched, self.people_in_range),
            "rmse_m": math.sqrt(self.sq_error_sum / self.people_matched) if self.people_matched else None,
            "id_switches": self.id_switches,
            "fragmentations": self.fragmentations,
            "tracks_in_range": self.tracks_in_range,
            "people_in_range": self.people_in_range,
            **_percentiles("latency_ms", self.latencies_ms),
            **_percentiles("detector_ms", self.detector_ms),
        }


def _ratio(num: int, den: int) -> float | None:
    return num / den if den else None


def _percentiles(key: str, values: list[float]) -> dict[str, float | None]:
    """``{key}_p50`` and ``{key}_p95`` of ``values`` (None for both when there are none)."""
    a = np.asarray(values, dtype=float)
    if not a.size:
        return {f"{key}_p50": None, f"{key}_p95": None}
    return {f"{key}_p50": float(np.percentile(a, 50)), f"{key}_p95": float(np.percentile(a, 95))}


def combine(scores: list[TrackingScore]) -> dict[str, float | int | None]:
    """Pool episodes: ratios over all scans (micro average), switches per episode."""
    n = len(scores)
    matched = sum(s.people_matched for s in scores)
    return {
        "episodes": n,
        "precision": _ratio(sum(s.tracks_matched for s in scores), sum(s.tracks_in_range for s in scores)),
        "recall": _ratio(matched, sum(s.people_in_range for s in scores)),
        "rmse_m": math.sqrt(sum(s.sq_error_sum for s in scores) / matched) if matched else None,
        "id_switches_per_episode": sum(s.id_switches for s in scores) / n if n else None,
        "fragmentations_per_episode": sum(s.fragmentations for s in scores) / n if n else None,
        **_percentiles("latency_ms", [v for s in scores for v in s.latencies_ms]),
        **_percentiles("detector_ms", [v for s in scores for v in s.detector_ms]),
    }


__all__ = ["TrackingScore", "combine"]
