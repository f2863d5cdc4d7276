"""The tracker's evidence over time: a track is reported once its detections' shape says 'a person'."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bt_companion.io import SensorExtrinsic
from bt_companion.model import Pose2D, RobotState
from bt_companion.perception.pipeline import HIDDEN_FRAC, PeoplePerception, StaticGround
from bt_companion.perception.track import PeopleTracker, TrackerConfig, scan_evidence
from bt_companion.perception.types import Detection, DetectionResult

DT = 0.1
SENSOR = np.zeros(2)


def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))


def _run(tracker: PeopleTracker, scans: int, score: float | None, xy=(3.0, 1.0), speed=(0.0, 0.0),
         hidden: bool | None = None, t0: float = 0.0) -> list[int]:
    """Feed one detection a scan; the number of reported tracks after each scan."""
    reported = []
    for k in range(scans):
        t = t0 + k * DT
        z = np.array([[xy[0] + speed[0] * t, xy[1] + speed[1] * t]])
        scores = None if score is None else np.array([score])
        flags = None if hidden is None else np.array([hidden])
        reported.append(len(tracker.step(t, z, SENSOR, scores, flags)))
    return reported


def _first(reported: list[int]) -> int | None:
    """1-based scan at which a track was first reported (None: never)."""
    return next((k + 1 for k, n in enumerate(reported) if n), None)


# -- scan_evidence ---------------------------------------------------------------------

def test_scan_evidence_is_the_clipped_logit_of_the_score():
    cfg = TrackerConfig()
    got = scan_evidence(np.array([0.5, 0.9, 0.1, 0.99, 0.0, 1.0]), 6, cfg)
    step = cfg.evidence_step_max
    assert got == pytest.approx([0.0, _logit(0.9), -_logit(0.9), step, -step, step])
    assert np.array_equal(scan_evidence(None, 3, cfg), np.full(3, step))  # no scores: sure, the full step
    assert scan_evidence(np.array([0.9]), 1, TrackerConfig(evidence_step_max=1.0)) == pytest.approx([1.0])
    with pytest.raises(ValueError, match="2 scores for 3 detections"):
        scan_evidence(np.array([0.5, 0.5]), 3, cfg)


# -- static tracks: shape alone --------------------------------------------------------

@pytest.mark.parametrize("score", [0.9, 0.6])
def test_a_static_detection_shaped_like_a_person_is_reported_once_the_evidence_is_enough(score):
    cfg = TrackerConfig()
    expected = max(cfg.birth_hits, math.ceil(cfg.report_evidence / _logit(score)))
    reported = _run(PeopleTracker(cfg), 30, score)
    assert _first(reported) == expected
    assert all(reported[expected - 1:])  # and stays reported


def test_a_static_detection_shaped_like_clutter_is_never_reported():
    assert not any(_run(PeopleTracker(), 60, 0.1))
    assert not any(_run(PeopleTracker(), 60, 0.5))  # a shape that says nothing, standing still: not either


def test_without_scores_a_track_is_reported_after_birth_hits_as_before():
    for hits in (1, 3, 5):
        assert _first(_run(PeopleTracker(TrackerConfig(birth_hits=hits)), 10, None)) == hits


def test_reported_until_the_evidence_falls_below_keep_evidence_and_the_cap_bounds_how_long_that_takes():
    """Evidence capped at +8 falls by logit(0.9) = 2.197 a scan: 5.80, 3.61, 1.41, -0.79 (kept), -2.99 (dropped)."""
    cfg = TrackerConfig()
    tr = PeopleTracker(cfg)
    assert all(_run(tr, 60, 0.9)[5:])  # 60 scans: far more than the cap needs
    step = _logit(0.9)
    drop = math.floor((cfg.evidence_cap - cfg.keep_evidence) / step) + 1  # the first scan below keep_evidence
    assert drop == 5
    low = _run(tr, 8, 0.1, t0=6.0)
    assert low[:drop - 1] == [1] * (drop - 1)  # still reported under report_evidence: hysteresis
    assert not any(low[drop - 1:])
    # ... and from -8 (capped on the way down too) back up: reported again at -8 + k * 2.197 >= 1.5
    back = _run(tr, 10, 0.9, t0=7.0)
    assert _first(back) == math.ceil((cfg.report_evidence + cfg.evidence_cap) / step) == 5


def test_a_higher_cap_takes_longer_to_drop():
    def scans_to_drop(cap: float) -> int:
        tr = PeopleTracker(TrackerConfig(evidence_cap=cap))
        _run(tr, 60, 0.95)
        low = _run(tr, 60, 0.05, t0=6.0)
        return low.index(0) + 1

    assert scans_to_drop(4.0) < scans_to_drop(8.0) < scans_to_drop(16.0)


def test_the_per_scan_step_limits_what_one_sure_scan_can_say():
    one_scan = TrackerConfig(birth_hits=1)
    assert _first(_run(PeopleTracker(one_scan), 5, 0.999)) == 1  # logit 6.9, clipped to 4: still >= 1.5
    small = TrackerConfig(birth_hits=1, evidence_step_max=0.6)
    assert _first(_run(PeopleTracker(small), 5, 0.999)) == 3  # 0.6 a scan: 1.8 >= 1.5 at the third


# -- walking ---------------------------------------------------------------------------

def test_a_walking_track_with_a_neutral_shape_is_reported_and_a_standing_one_is_not():
    walking = _run(PeopleTracker(), 20, 0.5, speed=(1.0, 0.0))
    assert _first(walking) is not None and _first(walking) <= 10
    assert all(walking[_first(walking) - 1:])
    assert not any(_run(PeopleTracker(), 20, 0.5))


def test_walking_lifts_the_evidence_only_to_just_over_the_reporting_line():
    """Shape evidence against a walker still counts in full: motion credit stops at report_evidence + 0.5."""
    cfg = TrackerConfig()
    tr = PeopleTracker(cfg)
    walking = _run(tr, 40, 0.5, speed=(1.0, 0.0))
    assert walking[-1] == 1
    # at most 2.0 after 40 walking scans: one clutter-shaped scan (-2.197, +0.5 for walking) keeps it over
    # keep_evidence, a second one drops it
    after = _run(tr, 2, 0.1, speed=(1.0, 0.0), t0=4.0)
    assert after == [1, 0]


def test_a_walker_shaped_like_clutter_is_never_reported():
    assert not any(_run(PeopleTracker(), 40, 0.1, speed=(1.0, 0.0)))


def test_a_walker_seen_through_gaps_earns_no_credit_for_moving():
    # a stretch of box face seen between walkers' legs moves with the gaps, at the walkers' pace
    assert not any(_run(PeopleTracker(), 40, 0.5, speed=(1.0, 0.0), hidden=True))
    assert any(_run(PeopleTracker(), 40, 0.5, speed=(1.0, 0.0), hidden=False))
    # shape evidence counts for it all the same
    assert any(_run(PeopleTracker(), 10, 0.9, speed=(1.0, 0.0), hidden=True))


def test_walking_credit_needs_walking_speed():
    slow = TrackerConfig(walking_speed_mps=2.0)
    assert not any(_run(PeopleTracker(slow), 40, 0.5, speed=(1.0, 0.0)))
    none = TrackerConfig(evidence_motion_step=0.0)
    assert not any(_run(PeopleTracker(none), 40, 0.5, speed=(1.0, 0.0)))


# -- inputs and config -----------------------------------------------------------------

def test_scores_and_hidden_flags_must_match_the_detections():
    tr = PeopleTracker()
    two = np.array([[1.0, 0.0], [2.0, 0.0]])
    with pytest.raises(ValueError, match="1 scores for 2 detections"):
        tr.step(0.0, two, SENSOR, np.array([0.9]))
    with pytest.raises(ValueError, match="3 hidden flags for 2 detections"):
        tr.step(0.0, two, SENSOR, np.array([0.9, 0.9]), np.array([True, False, False]))


def test_scores_stay_with_their_detections_when_non_finite_rows_are_dropped():
    def reported(scores):
        tr = PeopleTracker(TrackerConfig(birth_hits=1))
        return len(tr.step(0.0, np.array([[np.nan, 1.0], [1.0, 1.0]]), SENSOR, np.array(scores)))

    assert reported([0.1, 0.9]) == 1
    assert reported([0.9, 0.1]) == 0


def test_config_rejects_keep_evidence_above_report_evidence():
    with pytest.raises(ValueError, match="keep_evidence"):
        TrackerConfig(keep_evidence=2.0, report_evidence=1.5)
    with pytest.raises(ValueError, match="keep_evidence"):
        TrackerConfig.from_dict({"keep_evidence": 1.6})
    TrackerConfig(keep_evidence=1.5, report_evidence=1.5)  # equal: no hysteresis, allowed


# -- the pipeline passes the detector's scores and hidden flags on ---------------------

class _Scripted:
    """A detector that reports one detection at a walking position, with a given score and hidden share."""

    name = "scripted"

    def __init__(self, score: float, hidden_frac: float) -> None:
        self.score, self.hidden_frac, self.t = score, hidden_frac, 0.0

    def detect(self, points: np.ndarray, sensor: Pose2D, sensor_z_m: float = 0.4) -> DetectionResult:
        det = Detection(x=3.0 + 0.5 * self.t, y=1.0, n_points=50, score=self.score, hidden_frac=self.hidden_frac)
        self.t += DT
        return DetectionResult(detections=(det,))


@pytest.mark.parametrize(("score", "hidden_frac", "expected"), [
    (0.5, 0.0, True),  # walking: reported
    (0.5, HIDDEN_FRAC + 0.2, False),  # walking but mostly in a shadow: no credit
    (0.5, HIDDEN_FRAC, True),  # the limit itself still counts as seen
    (0.1, 0.0, False),  # walking, shaped like clutter
    (0.9, 0.9, True),  # hidden, but shaped like a person
])
def test_the_pipeline_hands_scores_and_hidden_flags_to_the_tracker(score, hidden_frac, expected):
    perception = PeoplePerception(detector=_Scripted(score, hidden_frac))
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0)
    tracks = ()
    for k in range(30):
        tracks = perception.process(np.zeros((0, 3), dtype=np.float32), k * DT, robot, SensorExtrinsic(z=0.4)).tracks
    assert (len(tracks) == 1) is expected


# -- seen through gaps: a piece of something static, or a walker behind the group -------------

class _BehindGaps:
    """One detection seen through gaps (mostly shadowed), moving at walking pace along a line.

    With ``on_static`` it slides along a box face that the detector reported as an obstacle
    beside it a moment before (the face seen between walkers' legs); without, it walks on free
    ground behind the group (a member about to join, seen through the same gaps).
    """

    name = "behind_gaps"

    def __init__(self, on_static: bool) -> None:
        self.on_static, self.t = on_static, 0.0

    def detect(self, points: np.ndarray, sensor: Pose2D, sensor_z_m: float = 0.4) -> DetectionResult:
        x = 3.0 + 0.8 * self.t
        det = Detection(x=x, y=1.0, n_points=50, score=0.5, hidden_frac=0.9)
        cells = np.array([[x + dx, 1.0 + dy] for dx in (-0.1, 0.0, 0.1) for dy in (-0.1, 0.0, 0.1)])
        self.t += DT
        if self.on_static:  # the whole face, x in 2.5..9 at y = 1, is an obstacle where the piece is not
            face = np.array([[fx, fy] for fx in np.arange(2.5, 9.0, 0.1) for fy in (0.9, 1.0, 1.1)
                             if abs(fx - x) > 0.25])
        else:
            face = np.zeros((0, 2))
        return DetectionResult(detections=(det,), obstacles=face, detection_cells=(cells,))


@pytest.mark.parametrize(("on_static", "expected"), [(True, False), (False, True)])
def test_a_piece_seen_through_gaps_earns_walking_credit_only_off_static_ground(on_static, expected):
    perception = PeoplePerception(detector=_BehindGaps(on_static))
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0)
    tracks = ()
    for k in range(40):
        tracks = perception.process(np.zeros((0, 3), dtype=np.float32), k * DT, robot, SensorExtrinsic(z=0.4)).tracks
    assert (len(tracks) == 1) is expected


def test_static_ground_counts_obstacles_from_a_moment_ago_not_the_last_scans():
    ground = StaticGround(cell_m=0.1, window_s=3.0, recent_s=0.5)
    piece = np.array([[1.05, 1.05], [1.15, 1.05]])
    ground.add(0.0, np.array([[1.05, 1.05]]))  # half the piece's cells were an obstacle at t = 0
    # no scan old enough yet: everything counts as static (the gaps alone decide, as before)
    assert ground.fractions(0.3, [piece]) == pytest.approx([1.0])
    ground.add(0.3, np.zeros((0, 2)))
    assert ground.fractions(0.6, [piece]) == pytest.approx([0.5])
    ground.add(0.6, np.array([[5.0, 5.0]]))
    assert ground.fractions(0.9, [piece]) == pytest.approx([0.5])  # the scan at 0.6 is too recent to count
    assert ground.fractions(3.2, [piece]) == pytest.approx([0.0])  # t = 0 forgotten, later scans free there
    assert ground.fractions(3.2, [np.zeros((0, 2))]) == pytest.approx([0.0])


def test_a_static_piece_whose_centre_jitters_earns_no_walking_credit():
    """A box face's centre jumps about from scan to scan (what is visible of it changes): the velocity
    estimate swings past walking speed now and then, but over a second its hits go nowhere. Its shape
    leans a little against a person (0.45 a scan): walking credit would tip it over."""
    rng = np.random.default_rng(3)
    tr = PeopleTracker()
    reported = []
    for k in range(60):
        z = np.array([[4.0, 1.0]]) + rng.normal(0.0, 0.2, size=(1, 2))
        reported.append(len(tr.step(k * DT, z, SENSOR, np.array([0.45]), np.array([False]))))
    assert not any(reported)
