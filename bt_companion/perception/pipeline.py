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
        latency = (time.perf_counter() - start) * 1000.0
        return PerceptionOutput(
            t=t, tracks=tracks, obstacles=result.obstacles, detections=result, latency_ms=latency,
            sensor=sensor,
        )


__all__ = ["PeoplePerception", "PerceptionOutput"]
