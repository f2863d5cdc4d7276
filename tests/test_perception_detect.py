"""The classical detector on hand-built clouds (exact ray casts) and on the simulator's LiDAR through the tracker."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bt_companion.errors import ConfigError
from bt_companion.io import SensorExtrinsic
from bt_companion.model import Pose2D, RobotState
from bt_companion.perception.detect import ClassicalDetector, DetectorConfig
from bt_companion.perception.factory import make_detector
from bt_companion.perception.pipeline import PeoplePerception
from bt_companion.perception.synthetic import Cylinder, cast, person, wall
from bt_companion.perception.transform import sensor_to_odom
from bt_companion.sim.lidar import LidarConfig
from bt_companion.sim.scenario import parse_scenario
from bt_companion.sim.simulation import SimConfig, Simulation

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
    with pytest.raises(ConfigError, match="takes no weights"):
        make_detector("classical", weights="people.pt")
    missing = "/nonexistent/dir/people.pt"
    with pytest.raises(ConfigError, match=f"weights not found: {missing}"):  # the learned one names the file
        make_detector("learned", weights=missing)
    with pytest.raises(ValueError, match="head_width_min"):
        DetectorConfig(head_width_min=0.7, head_width_max=0.5)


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
    """A 0.6 m wide, 1.2 m tall pillar: near, its top is out of view and only the width tells.

    Whatever it is judged, it must stay in the obstacle layer: the robot drives round it.
    """
    result = _detect([Cylinder(distance, 0.0, 0.3, 0.0, 1.2)])
    assert result.detections == ()
    on_pillar = np.hypot(result.obstacles[:, 0] - distance, result.obstacles[:, 1]) < 0.4
    assert on_pillar.sum() >= 5



@pytest.mark.parametrize("distance", [0.8, 0.9, 1.3])
def test_a_pillar_next_to_the_robot_is_an_obstacle_or_a_reported_person_in_every_scan(distance):
    """What the planner needs of anything it must not drive into: obstacle cells, or a reported track.

    Near the robot the pillar's top is out of view, so its shape says nothing (score 0.5)
    and the tracker never reports it standing still; it must then stay in the obstacle layer.
    """
    perception = PeoplePerception()
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0)
    for k in range(15):
        pts = cast([Cylinder(distance, 0.0, 0.3, 0.0, 1.2)], sensor_z_m=EXT.z, noise_m=0.01, seed=k)
        out = perception.process(pts, k * 0.1, robot, EXT)
        cells = np.hypot(out.obstacles[:, 0] - distance, out.obstacles[:, 1]) < 0.4
        reported = [tk for tk in out.tracks if math.hypot(tk.x - distance, tk.y) < 0.4]
        assert cells.sum() >= 5 or reported, f"scan {k}: the pillar is neither an obstacle nor a track"


# -- on the simulator's LiDAR, through the tracker: what is reported ----------------------

_SIM_SCENE = """\
format: bt_companion.scenario/1
name: standing
duration_s: 10
world: {{bounds_m: {{x: [-10, 20], y: [-8, 8]}}}}
robot: {{start: [0.0, 0.0, 0.0]}}
people:
  - {{id: 1, start: [18.0, -6.0], speed_mps: 1.0, path: [{{to: [18.0, -6.0], wait_s: 10}}], group: companion}}
{person}
obstacles: [{obstacle}]
"""
_STANDING = "  - {{id: 2, start: [4.0, 0.0], speed_mps: 1.0, path: [{{to: [4.0, 0.0], wait_s: 10}}], height_m: {h}}}"


def _sim_outputs(person: str = "", obstacle: str = "", scans: int = 20, seed: int = 0):
    """``scans`` scans (10 Hz) of the simulated MID-360 through PeoplePerception; the companion is out of range."""
    text = _SIM_SCENE.format(person=person, obstacle=obstacle)
    sim = Simulation(parse_scenario(text, "standing.yaml"), seed=seed,
                     config=SimConfig(perception="lidar", lidar=LidarConfig(points=20000)))
    perception = PeoplePerception()
    outs = []
    try:
        for k in range(scans):
            sim.advance_to(k * 0.1)
            frame = sim.sensor_frame()
            outs.append(perception.process(frame.points, frame.points_t, frame.robot, frame.extrinsic))
    finally:
        sim.close()
    return outs


def _near(items, xy=(4.0, 0.0), radius_m=0.4):
    return [it for it in items if math.hypot(it.x - xy[0], it.y - xy[1]) < radius_m]


@pytest.mark.parametrize("height_m", [1.1, 2.05])
def test_a_standing_child_and_a_tall_adult_at_4_m_are_reported(height_m):
    """Bodies from 1.0 to 2.1 m are people: a 1.1 m child and a 2.05 m adult, standing still 4 m away."""
    outs = _sim_outputs(person=_STANDING.format(h=height_m))
    dets = [_near(o.detections.detections) for o in outs]
    assert all(len(d) == 1 for d in dets)  # detected in every scan
    assert all(d[0].height_m == pytest.approx(height_m, abs=0.15) for d in dets)
    assert np.mean([d[0].score for d in dets[-10:]]) > 0.9  # their shape says 'person' over the scans
    for o in outs[5:]:  # reported from half a second on, and nothing else is
        assert len(o.tracks) == 1 and len(_near(o.tracks, radius_m=0.3)) == 1


@pytest.mark.parametrize("obstacle", [
    "{cylinder: {center: [4.0, 0.0], radius: 0.05, height_m: 2.0}}",  # a pole as tall as a person
    "{cylinder: {center: [4.0, 0.0], radius: 0.3, height_m: 1.0}}",  # a bin
    "{cylinder: {center: [4.0, 0.0], radius: 0.3, height_m: 1.2}}",  # a pillar
], ids=["pole", "bin", "pillar"])
def test_street_clutter_at_4_m_is_never_reported_and_stays_an_obstacle(obstacle):
    outs = _sim_outputs(obstacle=obstacle)
    for o in outs:
        assert all(d.score < 0.5 for d in _near(o.detections.detections))
        assert o.tracks == ()
        assert np.any(np.hypot(o.obstacles[:, 0] - 4.0, o.obstacles[:, 1]) < 0.4)
