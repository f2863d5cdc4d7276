"""The classical detector on hand-built clouds (exact ray casts against cylinders and boxes)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bt_companion.errors import ConfigError
from bt_companion.io import SensorExtrinsic
from bt_companion.model import Pose2D, RobotState
from bt_companion.perception.detect import ClassicalDetector, DetectorConfig
from bt_companion.perception.factory import make_detector
from bt_companion.perception.synthetic import Cylinder, cast, person, wall
from bt_companion.perception.transform import sensor_to_odom

EXT = SensorExtrinsic(z=0.4)


def _detect(shapes, robot=None, noise_m=0.01, keep_misses=False, seed=0):
    robot = robot or Pose2D(0.0, 0.0, 0.0)
    pts = cast(shapes, sensor_z_m=EXT.z, noise_m=noise_m, keep_misses=keep_misses, seed=seed)
    odom, sensor = sensor_to_odom(pts, robot, EXT)
    return ClassicalDetector().detect(odom, sensor, sensor_z_m=EXT.z)


def _sorted_xy(result):
    return sorted((round(d.x, 2), round(d.y, 2)) for d in result.detections)


@pytest.mark.parametrize("distance", [1.5, 3.0, 6.0])
def test_two_people_shoulder_to_shoulder_give_two_detections(distance):
    result = _detect(person(distance, 0.25) + person(distance, -0.25))
    assert len(result.detections) == 2
    ys = sorted(d.y for d in result.detections)
    assert ys[0] == pytest.approx(-0.25, abs=0.08)
    assert ys[1] == pytest.approx(0.25, abs=0.08)
    for d in result.detections:
        assert d.x == pytest.approx(distance, abs=0.1)


def test_centre_is_not_biased_toward_the_sensor():
    """The centroid of the visible half of a body sits ~0.15 m in front of its centre; ours does not."""
    errors = []
    for k in range(8):
        a = 2 * math.pi * k / 8
        x, y = 4.0 * math.cos(a), 4.0 * math.sin(a)
        result = _detect(person(x, y), seed=k)
        assert len(result.detections) == 1
        d = result.detections[0]
        errors.append(math.hypot(d.x - x, d.y - y))
    assert max(errors) < 0.07


def test_a_wall_gives_no_detection_and_becomes_obstacles():
    result = _detect([wall(4.0, -3.0, 4.0, 3.0, height_m=2.0)])
    assert result.detections == ()
    assert result.obstacles.shape[0] > 30
    assert np.all(np.abs(result.obstacles[:, 0] - 4.0) < 0.3)


def test_a_low_wall_and_a_tall_pole_are_not_people():
    shapes = [wall(3.0, -2.0, 3.0, 2.0, height_m=1.2), Cylinder(-2.0, 2.0, 0.15, 0.0, 3.0)]
    result = _detect(shapes)
    assert result.detections == ()
    assert result.obstacles.shape[0] > 0


def test_person_next_to_wall_is_found_and_wall_is_obstacle():
    result = _detect([*person(3.0, 0.0), wall(4.5, -3.0, 4.5, 3.0, height_m=2.0)])
    assert len(result.detections) == 1
    assert result.detections[0].x == pytest.approx(3.0, abs=0.1)
    assert result.obstacles[:, 0].min() > 4.0  # the person is not in the obstacle layer


def test_near_person_seen_only_up_to_the_hips_is_detected():
    """At 0.8 m the +52 deg beam tops out near 1.4 m: a full-height gate would miss this person."""
    result = _detect(person(0.8, 0.0))
    assert len(result.detections) == 1
    assert result.detections[0].height_m < 1.5


def test_nan_inf_rows_and_empty_clouds_are_handled():
    det = ClassicalDetector()
    sensor = Pose2D(0.0, 0.0, 0.0)
    empty = det.detect(np.zeros((0, 3), dtype=np.float32), sensor)
    assert empty.detections == () and empty.obstacles.shape == (0, 2)
    all_bad = np.array([[np.nan, 0, 0], [np.inf, 1, 1], [0, -np.inf, 1]], dtype=np.float32)
    assert det.detect(all_bad, sensor).detections == ()
    clean = _detect(person(3.0, 1.0))
    mixed = _detect(person(3.0, 1.0), keep_misses=True)  # every missed ray as a NaN row
    assert _sorted_xy(mixed) == _sorted_xy(clean)
    pts = cast(person(3.0, 1.0), sensor_z_m=EXT.z, noise_m=0.01)
    pts[::7] = np.inf
    odom, s = sensor_to_odom(pts, Pose2D(0, 0, 0), EXT)
    assert len(det.detect(odom, s).detections) == 1


def test_detections_are_in_odom_for_a_moved_and_turned_robot():
    robot = RobotState(t=0.0, x=5.0, y=-2.0, yaw=math.pi / 2)
    result = _detect(person(2.0, 0.0), robot=robot)
    assert len(result.detections) == 1
    assert result.detections[0].x == pytest.approx(5.0, abs=0.1)
    assert result.detections[0].y == pytest.approx(0.0, abs=0.1)


def test_a_row_of_people_is_split_one_detection_each():
    shapes = []
    for k in range(5):
        shapes += person(4.0, -1.0 + 0.5 * k)
    result = _detect(shapes)
    assert len(result.detections) == 5


def test_bad_cloud_shape_and_bad_config_are_clear_errors():
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        sensor_to_odom(np.zeros((3, 2)), Pose2D(0, 0, 0), EXT)
    with pytest.raises(ValueError, match="unknown detector parameter"):
        DetectorConfig.from_dict({"cell": 0.1})
    with pytest.raises(ConfigError, match="unknown detector"):
        make_detector("yolo")
    with pytest.raises(ConfigError, match="needs a weights path"):
        make_detector("learned")


def test_plane_ground_mode_handles_a_pitched_cloud():
    """With ground='plane' a floor tilted by 3 degrees (a pitching base) does not become obstacles."""
    pts = cast(person(3.0, 0.0), sensor_z_m=EXT.z, noise_m=0.01)
    odom, s = sensor_to_odom(pts, Pose2D(0, 0, 0), EXT)
    odom[:, 2] += np.tan(np.radians(3.0)) * odom[:, 0]
    band = ClassicalDetector(DetectorConfig()).detect(odom, s)
    plane = ClassicalDetector(DetectorConfig(ground="plane")).detect(odom, s)
    assert band.obstacles.shape[0] > plane.obstacles.shape[0]
    assert len(plane.detections) == 1


@pytest.mark.parametrize("distance", [0.9, 1.3, 2.5])
def test_a_pillar_beside_the_robot_is_not_a_person(distance):
    """A 0.6 m wide, 1.2 m tall pillar: near, its top is out of view and only the width tells."""
    result = _detect([Cylinder(distance, 0.0, 0.3, 0.0, 1.2)])
    assert result.detections == ()
    assert result.obstacles.shape[0] > 0
