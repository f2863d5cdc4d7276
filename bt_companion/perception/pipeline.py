"""One scan in, tracks and obstacles out: transform, detect, track.

The skill, the evaluation and the benchmark all run perception through this class, so
what is measured is what the robot runs.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from bt_companion.io import SensorExtrinsic
from bt_companion.model import Pose2D, RobotState, Track
from bt_companion.perception.detect import ClassicalDetector
from bt_companion.perception.shape import cell_keys
from bt_companion.perception.track import PeopleTracker
from bt_companion.perception.transform import sensor_to_odom
from bt_companion.perception.types import DetectionResult, Detector


@dataclass(frozen=True)
class PerceptionOutput:
    """What one scan produced: reported tracks, obstacle points (K, 2) in odom, detections."""

    t: float
    tracks: tuple[Track, ...]
    obstacles: np.ndarray
    detections: DetectionResult
    latency_ms: float = 0.0
    sensor: Pose2D = field(default_factory=lambda: Pose2D(0.0, 0.0, 0.0))


# A detection with more of its returns than this in the shadow of nearer things is seen
# through gaps: its track earns no credit for moving (see PeopleTracker.step).
HIDDEN_FRAC = 0.5
# A reported track this close to a detection stands on it: the detection's cells are a person's
# (a body's radius and the filter's lag).
CLAIM_RADIUS_M = 0.6
BODY_RADIUS_M = 0.4
# A detection seen through gaps earns no credit for moving only where this share of its cells
# held an obstacle a moment ago (StaticGround): a walker behind the group, seen through the
# same gaps as a box face, stands on free ground.
STATIC_FRAC = 0.2


class StaticGround:
    """Which grid cells held an obstacle (the detector's non-person layer) over the last few seconds.

    Why: a stretch of box face or wall seen between walkers' legs is a person-sized piece
    that moves with the gaps, at the walkers' pace, and must earn no credit for moving; a
    person walking behind the group, seen through the same gaps, must. What tells them
    apart is where they are: the face lies on cells that were an obstacle (the rest of
    the face, seen a moment earlier) and a walker does not, since nobody walks through a
    bin. Scans from ``recent_s`` to ``window_s`` ago count, so that a person's own cells
    in the last scans (a body the detector called an obstacle for a scan) do not.
    """

    def __init__(self, cell_m: float = 0.1, window_s: float = 3.0, recent_s: float = 0.5) -> None:
        self.cell_m = cell_m
        self.window_s = window_s
        self.recent_s = recent_s
        self._past: deque[tuple[float, np.ndarray]] = deque()

    def _keys(self, xy: np.ndarray) -> np.ndarray:
        return np.unique(cell_keys(np.asarray(xy, dtype=float).reshape(-1, 2), self.cell_m))

    def fractions(self, t: float, pieces: tuple[np.ndarray, ...] | list[np.ndarray]) -> np.ndarray:
        """Share of each piece's cells that held an obstacle ``recent_s``..``window_s`` before ``t``.

        1 for every piece while no scan is that old (the first half second of a run): with
        nothing to go by, a piece seen through gaps is taken for static, as it was before
        this test existed, rather than credited for moving.
        """
        old = [k for tt, k in self._past if t - self.window_s <= tt <= t - self.recent_s]
        if not old:
            return np.ones(len(pieces))
        keys = [self._keys(c) for c in pieces]
        want = np.concatenate(keys) if keys else np.zeros(0, dtype=np.int64)
        hit = np.zeros(want.shape[0], dtype=bool)
        for past in old:  # one sorted lookup a remembered scan (a union of them all costs 100x)
            if past.size:
                idx = np.minimum(np.searchsorted(past, want), past.size - 1)
                hit |= past[idx] == want
        out = np.zeros(len(pieces))
        start = 0
        for i, k in enumerate(keys):
            if k.size:
                out[i] = float(hit[start:start + k.size].mean())
            start += k.size
        return out

    def add(self, t: float, obstacles: np.ndarray) -> None:
        """Remember one scan's obstacle cells (K, 2) in odom."""
        self._past.append((t, self._keys(obstacles)))
        while self._past and self._past[0][0] < t - self.window_s:
            self._past.popleft()

    def reset(self) -> None:
        self._past.clear()


def seen_through_gaps(result: DetectionResult, static: StaticGround, t: float) -> np.ndarray:
    """Per detection: is it a piece of something static seen through gaps (no credit for moving)?

    Seen mostly through gaps in nearer things (``hidden_frac`` over ``HIDDEN_FRAC``), and
    lying on ground that was an obstacle a moment ago (``STATIC_FRAC`` of its cells). A
    detector that gives no cells falls back on the gaps alone. Remembers this scan's
    obstacle cells in ``static`` afterwards.
    """
    gaps = np.array([d.hidden_frac > HIDDEN_FRAC for d in result.detections], dtype=bool)
    cells = result.detection_cells
    if cells and gaps.any():
        gaps &= static.fractions(t, cells) > STATIC_FRAC
    static.add(t, result.obstacles)
    return gaps


class PeoplePerception:
    """Detector + tracker for a stream of scans in the sensor frame."""

    def __init__(self, detector: Detector | None = None, tracker: PeopleTracker | None = None) -> None:
        self.detector: Detector = detector or ClassicalDetector()
        self.tracker = tracker or PeopleTracker()
        self.static = StaticGround()

    def process(
        self, points: np.ndarray, t: float, robot: RobotState | Pose2D, extrinsic: SensorExtrinsic
    ) -> PerceptionOutput:
        """Run one scan (sensor frame, stamped ``t``) through detection and tracking."""
        start = time.perf_counter()
        odom, sensor = sensor_to_odom(points, robot, extrinsic)
        result = self.detector.detect(odom, sensor, sensor_z_m=extrinsic.z)
        scores = np.array([d.score for d in result.detections], dtype=float)
        hidden = seen_through_gaps(result, self.static, t)
        tracks = self.tracker.step(t, result.positions(), np.array([sensor.x, sensor.y]), scores, hidden)
        obstacles = self._unclaimed_cells(result, tracks)
        latency = (time.perf_counter() - start) * 1000.0
        return PerceptionOutput(
            t=t, tracks=tracks, obstacles=obstacles, detections=result, latency_ms=latency,
            sensor=sensor,
        )

    @staticmethod
    def _unclaimed_cells(result: DetectionResult, tracks: tuple[Track, ...]) -> np.ndarray:
        """The obstacle layer, with the cells of detections no reported track stands on put back,
        and without any cell within a body's radius of a reported track.

        A detection its own scan does not find person-like (score at most one half) is a person
        only where a reported track stands on it; elsewhere (a bin the tracker's evidence
        rejects) its cells are an obstacle like any other. One the scan finds person-like
        is left out of the costmap either way, as are all within reach of a reported track:
        a member's body put in the costmap for one scan would block the whole grid.
        """
        where = np.array([[tr.x, tr.y] for tr in tracks]).reshape(-1, 2)
        back = []
        for det, cells in zip(result.detections, result.detection_cells or (), strict=False):
            if cells.shape[0] == 0 or det.score > 0.5:
                continue
            if where.shape[0] and float(np.hypot(*(where - [det.x, det.y]).T).min()) <= CLAIM_RADIUS_M:
                continue
            back.append(cells)
        obstacles = np.concatenate([result.obstacles, *back]) if back else result.obstacles
        if where.shape[0] == 0 or obstacles.shape[0] == 0:
            return obstacles
        # nothing but the person stands within a body's radius of a reported person: a sliver
        # split off a body (a swinging arm) is the body, not an obstacle at the group's centre
        d2 = ((obstacles[:, None, :] - where[None, :, :]) ** 2).sum(axis=2).min(axis=1)
        return obstacles[d2 > BODY_RADIUS_M**2]


__all__ = ["PeoplePerception", "PerceptionOutput", "StaticGround", "seen_through_gaps"]
