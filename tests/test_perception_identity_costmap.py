"""One person, one ID and no obstacle: a walker lost for a moment keeps their ID, and their body stays out of
the costmap while an unreported bin stays in it."""

from __future__ import annotations

import numpy as np

from bt_companion.io import SensorExtrinsic
from bt_companion.model import RobotState
from bt_companion.perception.pipeline import BODY_RADIUS_M, CLAIM_RADIUS_M, PeoplePerception
from bt_companion.perception.track import PeopleTracker, TrackerConfig
from bt_companion.perception.types import Detection, DetectionResult

DT = 0.1


def test_a_walker_lost_for_a_moment_comes_back_under_their_id():
    """Their detection comes back 0.5 m behind the prediction (out of the normal gate): the reacquire gate."""
    tracker = PeopleTracker()
    t, x = 0.0, 2.0
    for _ in range(20):  # walk along x at 1 m/s
        tracks = tracker.step(t, np.array([[x, 0.0]]), np.zeros(2), np.array([0.95]))
        t, x = t + DT, x + 0.1
    (first,) = tracks
    # a neighbour's track takes the detection away for a few scans: nothing of this person is seen
    for _ in range(3):
        tracker.step(t, np.zeros((0, 2)), np.zeros(2))
        t, x = t + DT, x + 0.1
    # they come back 0.5 m behind the prediction (they slowed down while unseen): a new track is born
    x -= 0.5
    for _ in range(6):
        tracks = tracker.step(t, np.array([[x, 0.0]]), np.zeros(2), np.array([0.95]))
        t, x = t + DT, x + 0.1
    assert [tr.id for tr in tracks] == [first.id]
    assert abs(tracks[0].x - (x - 0.1)) < 0.15


def test_a_stranger_born_far_from_any_unseen_track_gets_a_new_id():
    tracker = PeopleTracker()
    t = 0.0
    for _ in range(10):
        tracker.step(t, np.array([[2.0, 0.0]]), np.zeros(2), np.array([0.95]))
        t += DT
    for _ in range(10):
        tracks = tracker.step(t, np.array([[6.0, 3.0]]), np.zeros(2), np.array([0.95]))
        t += DT
    stranger = [tr for tr in tracks if abs(tr.x - 6.0) < 0.1]
    assert len(stranger) == 1 and stranger[0].id != 1


def test_two_walkers_side_by_side_keep_two_ids():
    """Two people walking 0.6 m apart, both seen: neither takes the other's ID."""
    tracker = PeopleTracker(TrackerConfig())
    t = 0.0
    for k in range(30):
        z = np.array([[2.0 + 0.1 * k, 0.0], [2.0 + 0.1 * k, 0.6]])
        tracks = tracker.step(t, z, np.zeros(2), np.array([0.95, 0.95]))
        t += DT
    assert len({tr.id for tr in tracks}) == 2


class _Script:
    """A detector that returns given detections with cells, to test the pipeline's obstacle layer."""

    name = "script"

    def __init__(self, score: float) -> None:
        self.score = score

    def detect(self, points, sensor, sensor_z_m=0.4):
        det = Detection(x=3.0, y=0.0, n_points=50, height_m=1.7, width_m=0.4, score=self.score)
        cells = np.array([[3.0, 0.0], [3.1, 0.0], [3.0, 0.1]])
        far = np.array([[8.0, 2.0]])  # a wall cell far from anyone
        sliver = np.array([[3.2, 0.15]])  # a cell split off the body, within its radius
        return DetectionResult(detections=(det,), obstacles=np.concatenate([far, sliver]),
                               detection_cells=(cells,))


def _obstacles_after(score: float, scans: int) -> np.ndarray:
    perception = PeoplePerception(detector=_Script(score))
    robot, ext = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0), SensorExtrinsic(z=0.4)
    out = None
    for k in range(scans):
        out = perception.process(np.zeros((0, 3)), k * DT, robot, ext)
    assert out is not None
    return out.obstacles


def test_an_unreported_detection_unlike_a_person_stays_an_obstacle():
    obstacles = _obstacles_after(0.1, 10)  # never reported: a bin the tracker does not take for a person
    assert any(np.allclose(o, [3.0, 0.0]) for o in obstacles)
    assert any(np.allclose(o, [8.0, 2.0]) for o in obstacles)


def test_a_reported_person_leaves_no_cell_within_a_body_radius():
    obstacles = _obstacles_after(0.95, 10)
    assert BODY_RADIUS_M < CLAIM_RADIUS_M
    assert not any(np.hypot(*(o - [3.0, 0.0])) <= BODY_RADIUS_M for o in obstacles)  # body and sliver gone
    assert any(np.allclose(o, [8.0, 2.0]) for o in obstacles)  # the far wall stays


def test_a_person_like_detection_is_never_in_the_costmap_even_before_it_is_reported():
    obstacles = _obstacles_after(0.95, 1)  # first scan: no track reported yet
    assert not any(np.allclose(o, [3.0, 0.0]) for o in obstacles)


def test_an_unseen_track_and_a_seen_one_closer_than_two_bodies_merge_under_the_older_id():
    """A body split in two feeds a second track; when the first goes unseen beside it, one track is left."""
    tracker = PeopleTracker()
    t = 0.0
    for k in range(10):  # the body, and a sliver split off it 0.45 m away (no longer a twin of the detector's)
        z = np.array([[2.0 + 0.1 * k, 0.0], [2.0 + 0.1 * k, 0.45]])
        tracks = tracker.step(t, z, np.zeros(2), np.array([0.95, 0.95]))
        t += DT
    ids = sorted(tr.id for tr in tracks)
    assert len(ids) == 2
    # now only the sliver's track is fed, and it slides onto the body's line: the body's track goes unseen
    for k in range(10, 16):
        tracks = tracker.step(t, np.array([[2.0 + 0.1 * k, 0.1]]), np.zeros(2), np.array([0.95]))
        t += DT
    assert [tr.id for tr in tracks] == [ids[0]]
    assert abs(tracks[0].y - 0.1) < 0.1


def test_two_people_a_body_apart_do_not_merge():
    tracker = PeopleTracker()
    t = 0.0
    for k in range(10):
        z = np.array([[2.0 + 0.1 * k, 0.0], [2.0 + 0.1 * k, 0.6]])
        tracker.step(t, z, np.zeros(2), np.array([0.95, 0.95]))
        t += DT
    for k in range(10, 14):  # one of them is not seen for a few scans (hidden)
        tracks = tracker.step(t, np.array([[2.0 + 0.1 * k, 0.6]]), np.zeros(2), np.array([0.95]))
        t += DT
    assert len({tr.id for tr in tracks}) == 2
