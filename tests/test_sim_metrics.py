"""Metric definitions (docs/ARCHITECTURE.md Metrics) on hand-made inputs: lag, distances, Jaccard, delays."""

from __future__ import annotations

import numpy as np
import pytest

from bt_companion.sim.metrics import EpisodeMetrics, jaccard

ROBOT = np.zeros(2)


def feed(m: EpisodeMetrics, distances: list[float], dt: float = 0.05, contacts=None) -> None:
    t = m.time_s
    for k, d in enumerate(distances):
        t += dt
        m.update(t, dt, ROBOT, np.array([[d, 0.0], [d + 1.0, 0.0]]), (contacts or {}).get(k, set()))


def test_lag_failure_fires_only_after_more_than_5s_beyond_2_5m():
    m = EpisodeMetrics()
    feed(m, [1.0] * 20 + [3.0] * 100)  # exactly 5.0 s beyond 2.5 m
    assert m.lag_failure_s is None and m.result([])["success"] is True
    assert m.lag_max_s == pytest.approx(5.0)
    feed(m, [3.0])  # 5.05 s
    r = m.result([])
    assert r["success"] is False and r["lag_failure_s"] == pytest.approx(1.0 + 5.05)


def test_lag_run_resets_when_the_robot_catches_up():
    m = EpisodeMetrics()
    feed(m, [3.0] * 90 + [2.0] + [3.0] * 90)
    r = m.result([])
    assert r["success"] is True and r["lag_max_s"] == pytest.approx(4.5)


def test_distances_use_the_nearest_member_and_time_weighting():
    m = EpisodeMetrics()
    feed(m, [1.0] * 10 + [0.4] * 10 + [2.0] * 20)
    r = m.result([])
    assert r["comfortable_distance_m"] == pytest.approx((10 * 1.0 + 10 * 0.4 + 20 * 2.0) / 40, abs=1e-4)
    assert r["min_member_distance_m"] == pytest.approx(0.4)
    assert r["intimate_intrusion_s"] == pytest.approx(0.5)


def test_steps_without_members_are_skipped():
    m = EpisodeMetrics()
    m.update(0.05, 0.05, ROBOT, np.zeros((0, 2)), set())
    feed(m, [1.5] * 4)
    assert m.result([])["comfortable_distance_m"] == pytest.approx(1.5)


def test_collisions_count_onsets_and_fail_the_episode():
    m = EpisodeMetrics()
    feed(m, [1.0] * 10, contacts={2: {"person1"}, 3: {"person1"}, 6: {"wall"}})
    r = m.result([])
    assert r["collision"] is True and r["success"] is False
    assert r["collision_count"] == 2 and r["collided_with"] == ["person1", "wall"]
    assert r["first_collision_s"] == pytest.approx(0.15)


def test_group_accuracy_is_time_mean_jaccard_and_null_without_beliefs():
    m = EpisodeMetrics()
    assert m.result([])["group_id_accuracy"] is None
    truth = frozenset({1, 2, 3})
    m.add_belief(0.0, None, truth)
    m.add_belief(0.1, frozenset({1, 2}), truth)
    m.add_belief(0.2, frozenset({1, 2, 3}), truth)
    m.add_belief(0.3, frozenset({1, 2, 3, 9}), truth)
    assert m.result([])["group_id_accuracy"] == pytest.approx((0 + 2 / 3 + 1 + 3 / 4) / 4, abs=1e-4)  # rounded
    assert jaccard(frozenset(), frozenset()) == 1.0


def test_membership_change_delay():
    m = EpisodeMetrics()
    for k in range(100):  # ticks at 10 Hz; 3 leaves at t = 3 s, the belief drops them at t = 4.2 s
        t = k * 0.1
        truth = frozenset({1, 2, 3}) if t < 3.0 else frozenset({1, 2})
        believed = frozenset({1, 2, 3}) if t < 4.2 - 1e-9 else frozenset({1, 2})
        if 5.0 <= t < 5.1:
            believed = frozenset({1, 2, 3})  # a flicker back: the delay counts from the last agreement
        m.add_belief(t, believed, truth)
    delay, missed = m.membership_delays([(3.0, 3, "leaves")])
    assert delay == pytest.approx(5.1 - 3.0) and missed == 0
    delay, missed = m.membership_delays([(3.0, 4, "joins")])
    assert delay is None and missed == 1
    assert m.membership_delays([]) == (None, 0)
