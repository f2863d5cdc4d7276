"""DetectPeople: the sensor frame in, tracked people and obstacle points out."""

from __future__ import annotations

from typing import Any

import numpy as np
import py_trees
from py_trees.ports import PortInformation

from bt_companion.arrays import finite_rows_mask
from bt_companion.io import SensorFrame
from bt_companion.perception.detect import DetectorConfig
from bt_companion.perception.factory import DETECTORS, make_detector
from bt_companion.perception.pipeline import PeoplePerception
from bt_companion.perception.track import PeopleTracker, TrackerConfig
from bt_companion.track_hold import FiniteTrackHold
from bt_companion.tree.skill import Param, Skill, config_from, params_from

Status = py_trees.common.Status

_DETECTOR_NAMES = {"cell_m": "cluster_tolerance_m", "person_max_top_m": "person_max_height_m"}


class DetectPeople(Skill):
    """Detect and track people in the LiDAR scan (or pass the sim's oracle tracks through).

    A LiDAR frame's points (sensor frame) are moved to odom with the frame's robot pose
    and extrinsic, run through the detector and the Kalman tracker, and published as
    tracks with stable IDs plus the non-person obstacle points. A scan is processed once:
    ticks faster than the 10 Hz scan rate republish the last result, so the tracker sees
    each scan exactly once. In the sim's oracle mode (``frame.tracks`` set) the noisy
    ground truth passes straight through, which lets the rest of the tree be tested apart
    from perception. FAILURE only while no data has ever arrived.
    """

    INPUT_PORTS = {
        "frame": PortInformation(data_type=SensorFrame, required=True, description="newest sensor frame"),
    }
    OUTPUT_PORTS = {
        "tracks": PortInformation(data_type=tuple, required=True, description="tracked people (model.Track)"),
        "obstacles": PortInformation(
            data_type=np.ndarray, required=False, description="(K, 2) non-person obstacle points in odom"
        ),
    }
    PARAMETERS = {
        "detector": Param(str, default="classical", choices=DETECTORS, description="people detector"),
        "weights": Param(str, default=None, nullable=True,
                         description="checkpoint path for the learned detector (default: the shipped weights)"),
        **params_from(DetectorConfig, only=("cell_m", "max_range_m", "person_max_top_m"), names=_DETECTOR_NAMES),
        **params_from(TrackerConfig, only=("birth_hits", "death_timeout_s", "history_s")),
    }

    def __init__(self, name: str | None = None, **params: Any) -> None:
        super().__init__(name=name, **params)
        p = self.params
        # built at load time (py_trees: construct in __init__), so a bad value or a missing
        # checkpoint is a tree error with file:line, never a tick's
        detector = make_detector(
            p.detector, weights=p.weights, cell_m=p.cluster_tolerance_m, max_range_m=p.max_range_m,
            person_max_top_m=p.person_max_height_m,
        )
        tracker_cfg = config_from(TrackerConfig, p, report_coast_s=min(TrackerConfig.report_coast_s,
                                                                      p.death_timeout_s))
        self._perception = PeoplePerception(detector=detector, tracker=PeopleTracker(tracker_cfg))
        self._last_points_t: float | None = None
        self._have_output = False
        self._hold = FiniteTrackHold()  # oracle tracks: a NaN estimate is held, not dropped

    def update(self) -> Status:
        frame = self.read_input("frame")
        if frame is None:
            return self._no_data("no sensor frame yet")
        if frame.tracks is not None:
            obstacles = np.asarray(frame.obstacles if frame.obstacles is not None else np.zeros((0, 2)),
                                   dtype=float).reshape(-1, 2)
            tracks = self._hold(frame.tracks, frame.t)
            dropped = len(frame.tracks) - len(tracks)
            self._publish(tracks, obstacles[finite_rows_mask(obstacles)])
            broken = (f" ({self._hold.held} non-finite held on their last estimate)" if self._hold.held else "") + (
                f" ({dropped} non-finite dropped)" if dropped else "")
            self.feedback_message = f"oracle: {len(tracks)} tracks{broken}"
            return Status.SUCCESS
        if frame.points is None:
            return self._no_data("frame has neither points nor oracle tracks")
        stamp = frame.points_t if frame.points_t is not None else frame.t
        if self._last_points_t is not None and stamp == self._last_points_t:
            return Status.SUCCESS  # same scan: the outputs already hold its result
        if self._perception.tracker.time is not None and stamp < self._perception.tracker.time:
            self._perception.tracker.reset()  # the clock went back (sim reset): start over
        out = self._perception.process(frame.points, stamp, frame.robot, frame.extrinsic)
        self._last_points_t = stamp
        self._publish(out.tracks, out.obstacles)
        self.feedback_message = (
            f"lidar: {len(out.detections.detections)} detections, {len(out.tracks)} tracks, "
            f"{out.latency_ms:.1f} ms"
        )
        return Status.SUCCESS

    def _publish(self, tracks: tuple, obstacles: np.ndarray) -> None:
        self._set_output("tracks", tracks)
        self._set_output("obstacles", obstacles)
        self._have_output = True

    def _no_data(self, why: str) -> Status:
        self.feedback_message = why
        return Status.SUCCESS if self._have_output else Status.FAILURE


__all__ = ["DetectPeople"]
