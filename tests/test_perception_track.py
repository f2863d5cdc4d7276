"""The Kalman tracker: birth, death, stable IDs, occlusion, velocity, history."""

from __future__ import annotations

import numpy as np
import pytest

from bt_companion.io import SensorExtrinsic
from bt_companion.model import RobotState
from bt_companion.perception.pipeline import PeoplePerception
from bt_companion.perception.synthetic import cast, person, ray_directions
from bt_companion.perception.track import PeopleTracker, TrackerConfig

DT = 0.1


def _walk(tracker, positions_at, t0=0.0, steps=30):
    out = ()
    for k in range(steps):
        t = t0 + k * DT
        out = tracker.step(t, np.asarray(positions_at(t), dtype=float).reshape(-1, 2))
    return out


def test_birth_after_k_hits_and_velocity_estimate():
    tr = PeopleTracker(TrackerConfig(birth_hits=3))
    assert tr.step(0.0, np.array([[0.0, 0.0]])) == ()
    assert tr.step(0.1, np.array([[0.1, 0.0]])) == ()
    assert len(tr.step(0.2, np.array([[0.2, 0.0]]))) == 1
    tracks = _walk(tr, lambda t: [[1.0 * t, 0.5 * t]], t0=0.3, steps=30)
    (track,) = tracks
    assert track.vx == pytest.approx(1.0, abs=0.1)
    assert track.vy == pytest.approx(0.5, abs=0.1)
    assert track.heading == pytest.approx(np.arctan2(0.5, 1.0), abs=0.1)
    assert track.history.shape[1] == 3
    assert track.history[-1, 0] == pytest.approx(track.t)
    assert track.history[0, 0] >= track.t - tr.config.history_s - 1e-9


def test_id_survives_a_0_8_s_occlusion_and_ids_are_never_reused():
    """Two people walk side by side; B is hidden for 0.8 s and comes back with its own ID."""
    tr = PeopleTracker()
    a = lambda t: [1.2 * t, 0.0]  # noqa: E731
    b = lambda t: [1.2 * t, 0.6]  # noqa: E731
    tracks = _walk(tr, lambda t: [a(t), b(t)], steps=20)
    ids = {round(t.y / 0.6): t.id for t in tracks}
    assert set(ids) == {0, 1}
    t = 20 * DT
    for _ in range(8):  # 0.8 s with only A visible
        tr.step(t, np.array([a(t)]))
        t += DT
    for _ in range(10):
        tracks = tr.step(t, np.array([a(t), b(t)]))
        t += DT
    again = {round(tk.y / 0.6): tk.id for tk in tracks}
    assert again == ids


def test_track_dies_after_timeout_and_a_new_person_gets_a_new_id():
    cfg = TrackerConfig(death_timeout_s=1.0)
    tr = PeopleTracker(cfg)
    (first,) = _walk(tr, lambda t: [[2.0, 2.0]], steps=10)
    t = 1.0
    while t < 2.5:
        tr.step(t, np.zeros((0, 2)))
        t += DT
    assert tr.tracks() == ()
    (second,) = _walk(tr, lambda t: [[2.0, 2.0]], t0=t, steps=5)
    assert second.id > first.id


def test_coasting_track_is_reported_with_lower_confidence_then_dropped():
    tr = PeopleTracker(TrackerConfig(report_coast_s=0.5, death_timeout_s=1.0))
    _walk(tr, lambda t: [[1.0 * t, 0.0]], steps=10)
    (coasting,) = tr.step(1.2, np.zeros((0, 2)))
    assert coasting.confidence < 1.0
    assert coasting.x == pytest.approx(1.2, abs=0.1)  # predicted forward, not frozen
    assert tr.step(1.7, np.zeros((0, 2))) == ()


def test_crossing_people_keep_their_ids():
    tr = PeopleTracker()

    def pos(t):
        return [[-2.0 + 1.0 * t, -0.6 + 0.3 * t], [2.0 - 1.0 * t, 0.6 - 0.3 * t]]

    start = _walk(tr, pos, steps=10)
    id_left = min(start, key=lambda tk: tk.x).id
    end = _walk(tr, pos, t0=1.0, steps=30)
    assert max(end, key=lambda tk: tk.x).id == id_left  # the one that started left is now right


def test_out_of_order_scan_is_refused():
    tr = PeopleTracker()
    tr.step(1.0, np.zeros((0, 2)))
    with pytest.raises(ValueError, match="older than the previous"):
        tr.step(0.5, np.zeros((0, 2)))


def test_nan_detections_are_ignored():
    tr = PeopleTracker(TrackerConfig(birth_hits=1))
    out = tr.step(0.0, np.array([[np.nan, 1.0], [1.0, 1.0]]))
    assert len(out) == 1


def test_pipeline_keeps_id_through_a_0_8_s_occlusion_in_point_clouds():
    """End to end on clouds: B walks behind A (seen from the robot) for 0.8 s, then reappears."""
    ext = SensorExtrinsic(z=0.4)
    perception = PeoplePerception()
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0)

    def scene(t, hidden):
        shapes = person(3.0, -1.0 + 0.5 * t)
        if not hidden:
            shapes += person(4.5, -1.0 + 0.5 * t + 0.9)
        k = round(t / DT)  # the MID-360's pattern does not repeat: each scan falls between the last
        return cast(shapes, sensor_z_m=ext.z, noise_m=0.01, seed=k, directions=ray_directions(shift=0.618034 * k))

    t = 0.0
    tracks = ()
    for _ in range(15):
        tracks = perception.process(scene(t, False), t, robot, ext).tracks
        t += DT
    assert len(tracks) == 2
    far_id = max(tracks, key=lambda tk: tk.x).id
    for _ in range(8):
        perception.process(scene(t, True), t, robot, ext)
        t += DT
    for _ in range(5):
        tracks = perception.process(scene(t, False), t, robot, ext).tracks
        t += DT
    assert len(tracks) == 2
    assert max(tracks, key=lambda tk: tk.x).id == far_id


def test_member_hidden_for_seconds_behind_a_nearer_person_keeps_its_id():
    """A and B walk away from the sensor; B falls in behind A, is hidden for 5 s, steps out again.

    While hidden, B is predicted walking with the visible people near it (here A).
    """
    tr = PeopleTracker()
    sensor = np.zeros(2)

    def b_offset(t):  # B's sideways offset: beside A, then behind it (0), then out again
        if t < 1.0:
            return 0.6
        if t < 2.0:
            return 0.6 * (2.0 - t)
        return 0.0 if t < 7.0 else 0.4

    t, tracks, hidden = 0.0, (), ()
    b_id = None
    while t < 7.6:
        a = [2.0 + t, 0.0]
        b = [3.2 + t, b_offset(t)]
        visible = [a] if 2.0 <= t < 7.0 else [a, b]
        tracks = tr.step(t, np.array(visible), sensor)
        if b_id is None and t > 0.5:
            b_id = max(tracks, key=lambda tk: tk.x).id
        if 6.0 < t < 7.0:
            hidden = tracks
        t = round(t + DT, 6)
    (b_hidden,) = [tk for tk in hidden if tk.id == b_id]  # reported while hidden ...
    assert b_hidden.confidence < 1.0  # ... as a belief, not a sighting
    assert b_hidden.x == pytest.approx(3.2 + 6.9, abs=0.4)  # walked on with A
    assert b_id in {tk.id for tk in tracks}  # and found again under its own ID
    assert len(tracks) == 2


def test_missed_track_in_plain_view_is_not_kept_as_hidden():
    tr = PeopleTracker(TrackerConfig(death_timeout_s=1.0))
    sensor = np.zeros(2)
    t = 0.0
    for _ in range(10):
        tr.step(t, np.array([[2.0, 0.0], [2.0, 3.0]]), sensor)
        t += DT
    for _ in range(15):  # the second person vanishes; nobody stands between it and the sensor
        tracks = tr.step(t, np.array([[2.0, 0.0]]), sensor)
        t += DT
    assert len(tracks) == 1


def test_member_who_sped_up_while_hidden_is_reacquired_under_its_id():
    """B is hidden behind A for 4 s and comes out 0.9 m ahead of where walking with A puts it."""
    tr = PeopleTracker()
    sensor = np.zeros(2)
    t, b_id, tracks = 0.0, None, ()
    while t < 6.0:
        a = [2.0 + t, 0.0]
        if t < 1.0:
            visible = [a, [3.2 + t, 0.6]]
        elif t < 2.0:
            visible = [a, [3.2 + t, 0.6 * (2.0 - t)]]
        elif t < 5.5:
            visible = [a]  # hidden behind A (and, unseen, pulling 0.9 m ahead)
        else:
            visible = [a, [3.2 + t + 0.9, 0.4]]
        tracks = tr.step(t, np.array(visible), sensor)
        if b_id is None and t > 0.5:
            b_id = max(tracks, key=lambda tk: tk.x).id
        t = round(t + DT, 6)
    assert len(tracks) == 2
    assert b_id in {tk.id for tk in tracks}
    assert max(tracks, key=lambda tk: tk.x).id == b_id


def test_a_hidden_track_that_stood_stays_put_while_a_group_walks_past():
    """A bin-like thing (standing, seen for seconds) falls in the shadow of a passing walker.

    It must stay where it stood: walking it on with the passer-by would carry a ghost along.
    """
    tr = PeopleTracker()
    sensor = np.zeros(2)
    t = 0.0
    for _ in range(20):  # it stands at (4, 0) for 2 s; the walker approaches from the side
        tr.step(t, np.array([[4.0, 0.0], [2.0, -1.0 + 0.5 * t]]), sensor)
        t = round(t + DT, 6)
    (stander,) = [k for k in tr._tracks if abs(k.x[0] - 4.0) < 0.3]
    for _ in range(20):  # the walker now walks along the line of sight at (2, 0), away; the stander is hidden
        tr.step(t, np.array([[2.0 + 0.6 * (t - 2.0), 0.0]]), sensor)
        t = round(t + DT, 6)
    assert stander.occluded
    assert stander.x[0] == pytest.approx(4.0, abs=0.1) and stander.x[1] == pytest.approx(0.0, abs=0.1)


def test_a_hidden_walker_still_walks_with_its_group():
    """The other side of the rule above: a person who was walking when hidden walks on (B behind A)."""
    tr = PeopleTracker()
    sensor = np.zeros(2)
    t = 0.0
    while t < 4.0:
        a = [2.0 + t, 0.0]
        b = [3.2 + t, 0.6 if t < 1.0 else 0.0]
        tr.step(t, np.array([a, b] if t < 1.5 else [a]), sensor)
        t = round(t + DT, 6)
    b_track = max(tr._tracks, key=lambda k: k.x[0])
    assert b_track.occluded
    assert b_track.x[0] == pytest.approx(3.2 + 3.9, abs=0.4)


def test_the_wide_reacquire_gate_is_for_reported_people_only():
    """An unreported track (clutter-shaped) does not take a detection 1 m off with the grown gate."""
    cfg = TrackerConfig()
    sensor = np.zeros(2)
    for score, expect_same in ((0.05, False), (0.95, True)):
        tr = PeopleTracker(cfg)
        t = 0.0
        for _ in range(10):
            tr.step(t, np.array([[4.0, 0.0], [2.0, 0.0]]), sensor, np.array([score, 0.95]))
            t = round(t + DT, 6)
        (far,) = [k for k in tr._tracks if abs(k.x[0] - 4.0) < 0.3]
        for _ in range(20):  # hidden behind the nearer person for 2 s
            tr.step(t, np.array([[2.0, 0.0]]), sensor, np.array([0.95]))
            t = round(t + DT, 6)
        tr.step(t, np.array([[2.0, 0.0], [4.0, 1.0]]), sensor, np.array([0.95, 0.5]))  # something 1 m off
        got = [k for k in tr._tracks if k.id == far.id]
        assert (bool(got) and abs(got[0].x[1] - 1.0) < 0.3) == expect_same


def test_a_hidden_member_does_not_take_the_detection_of_the_person_in_front():
    """In single file, B hides behind A; B's coasting prediction drifts back onto A's next detection,
    which jumps sideways (half of A hidden). A keeps its detection and its ID, and B lives on hidden."""
    tr = PeopleTracker()
    sensor = np.zeros(2)
    t = 0.0
    while t < 3.0:  # A at 2 m ahead, B 0.8 m behind A, both walking away; B hidden from t = 1
        a = [2.0 + t, 0.0]
        b = [2.8 + t, 0.0]
        tr.step(t, np.array([a, b] if t < 1.0 else [a]), sensor)
        t = round(t + DT, 6)
    ids = {k.id for k in tr._tracks if k.confirmed}
    a_track = min(tr._tracks, key=lambda k: k.x[0])
    b_track = max(tr._tracks, key=lambda k: k.x[0])
    b_track.x[0] -= 0.3  # B's prediction ran back towards A while hidden
    a_track.x[1] += 0.2  # and A's estimate drifted sideways on biased detections
    tr.step(t, np.array([[2.0 + t, -0.2]]), sensor)  # A's detection, off to the other side
    assert b_track.misses > 0  # B did not take A's detection: it is still hidden, behind A
    assert b_track.occluded
    assert {k.id for k in tr._tracks if k.confirmed} == ids  # and nobody was merged away
