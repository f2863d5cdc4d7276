"""One scan in, tracks and obstacles out: transform, detect, track.

The skill, the evaluation and the benchmark all run perception through this class, so
what is measured is what the robot runs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from bt_companion.io import SensorExtrinsic
from bt_companion.model import Pose2D, RobotState, Track
from bt_companion.perception.detect import ClassicalDetector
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


class PeoplePerception:
    """Detector + tracker for a stream of scans in the sensor frame."""

    def __init__(self, detector: Detector | None = None, tracker: PeopleTracker | None = None) -> None:
        self.detector: Detector = detector or ClassicalDetector()
        self.tracker = tracker or PeopleTracker()

    def process(
        self, points: np.ndarray, t: float, robot: RobotState | Pose2D, extrinsic: SensorExtrinsic
    ) -> PerceptionOutput:
        """Run one scan (sensor frame, stamped ``t``) through detection and tracking."""
        start = time.perf_counter()
        odom, sensor = sensor_to_odom(points, robot, extrinsic)
        result = self.detector.detect(odom, sensor, sensor_z_m=extrinsic.z)
        scores = np.array([d.score for d in result.detections], dtype=float)
        hidden = np.array([d.hidden_frac > HIDDEN_FRAC for d in result.detections], dtype=bool)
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


__all__ = ["PeoplePerception", "PerceptionOutput"]
