"""What a people detector returns, and the protocol every detector implements.

Kept apart from the detectors themselves so the tracker, the skill and the evaluation
depend only on this small contract, and a learned detector can replace the classical
one without anybody else changing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from bt_companion.model import Pose2D


@dataclass(frozen=True)
class Detection:
    """One person seen in one scan: centre on the ground plane in odom and a few cluster facts.

    ``height_m`` is the highest point of the cluster above the ground (a lower bound of
    the person's height when the top is outside the field of view), ``width_m`` the
    largest horizontal extent and ``score`` the detector's probability, from this scan
    alone, that it is a person (0.5: its shape says nothing either way). ``hidden_frac``
    is the share of its returns in the shadow of something nearer: a piece seen mostly
    through gaps (a wall between walkers' legs) earns its track no credit for moving.
    """

    x: float
    y: float
    n_points: int = 0
    height_m: float = 0.0
    width_m: float = 0.0
    score: float = 1.0
    hidden_frac: float = 0.0

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y], dtype=float)


@dataclass(frozen=True)
class DetectionResult:
    """A detector's answer for one scan: people, plus obstacle points for the costmap.

    ``obstacles`` is an (K, 2) array of points in odom (one per occupied grid cell of every
    cluster that is not a person), so the costmap and the interaction space see walls and
    furniture without the people in them.
    """

    def __post_init__(self) -> None:
        if self.detection_cells and len(self.detection_cells) != len(self.detections):
            raise ValueError(f"{len(self.detection_cells)} detection_cells for {len(self.detections)} detections")

    detections: tuple[Detection, ...]
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    #: Optional, one (K, 2) array a detection: the obstacle cells its piece covers, left out of
    #: ``obstacles``. The perception pipeline puts back those of detections that no reported
    #: track stands on (a bin the tracker has not taken for a person stays in the costmap).
    detection_cells: tuple[np.ndarray, ...] = ()

    def positions(self) -> np.ndarray:
        """(M, 2) array of detection centres, for the tracker's assignment."""
        if not self.detections:
            return np.zeros((0, 2))
        return np.array([[d.x, d.y] for d in self.detections], dtype=float)


@runtime_checkable
class Detector(Protocol):
    """Point cloud in odom -> people and obstacles.

    ``points`` is an (N, 3) array in odom with z measured up from the ground; it may hold
    NaN/inf rows (a LiDAR reports them for rays with no return) and may be empty.
    ``sensor`` is the sensor's planar pose in odom: detectors use it to crop by range and
    to correct the centre of a body whose far side the sensor cannot see; ``sensor_z_m``
    is its height above the ground, which sets what part of a near body is in view.
    """

    name: str

    def detect(self, points: np.ndarray, sensor: Pose2D, sensor_z_m: float = 0.4) -> DetectionResult:
        """Return the people and obstacle points in ``points``."""
        ...
