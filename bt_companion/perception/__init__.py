"""People from the LiDAR: point cloud -> detections (detect.py) -> tracks with stable IDs (track.py).

``PeoplePerception`` (pipeline.py) runs both on a sensor-frame scan; the DetectPeople skill,
``bt-companion eval-perception`` and benchmarks/bench_perception.py all go through it.
Detectors follow the ``Detector`` protocol (types.py); ``make_detector`` picks the classical
one (default) or the learned PointNet piece classifier (learned.py, shipped weights; imports torch on demand).
"""

from bt_companion.perception.detect import ClassicalDetector, DetectorConfig
from bt_companion.perception.factory import make_detector
from bt_companion.perception.pipeline import PeoplePerception, PerceptionOutput
from bt_companion.perception.track import PeopleTracker, TrackerConfig
from bt_companion.perception.types import Detection, DetectionResult, Detector

__all__ = [
    "ClassicalDetector",
    "Detection",
    "DetectionResult",
    "Detector",
    "DetectorConfig",
    "PeoplePerception",
    "PeopleTracker",
    "PerceptionOutput",
    "TrackerConfig",
    "make_detector",
]
