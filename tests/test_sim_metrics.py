"""Metric definitions (docs/ARCHITECTURE.md Metrics) on hand-made inputs: lag, distances, Jaccard, delays,
and the safety invariants (collisions moving / at rest, intrusions, stale stops, failure labels)."""

from __future__ import annotations

import numpy as np
import pytest

from bt_companion.sim.metrics import EpisodeMetrics, convex_hull, inside_group, jaccard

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



def test_a_newcomer_never_taken_in_is_counted_as_handled_like_an_obstacle():
    m = EpisodeMetrics()
    assert m.newcomers_excluded([(3.0, 4, "joins")]) is None  # no belief reported: nothing to judge
    for k in range(100):  # 4 joins at t = 3 s and leaves again at t = 8 s; 5 joins at t = 4 s
        t = k * 0.1
        believed = frozenset({1, 2}) | (frozenset({5}) if t >= 6.0 else frozenset())
        m.add_belief(t, believed, frozenset({1, 2}))
    events = [(3.0, 4, "joins"), (4.0, 5, "joins"), (8.0, 4, "leaves")]
    assert m.newcomers_excluded(events) == 1  # 4 was never believed while a member; 5 was, from 6 s
    assert m.membership_delays(events) == (pytest.approx((2.0 + 0.0) / 2), 1)  # 5 after 2 s, 4's leave at once
    assert m.result(events)["newcomers_excluded"] == 1

# -- safety invariants (issue 10) ---------------------------------------------------------------
def step(m: EpisodeMetrics, robot, members, others=(), leavers=(), contacts=(), speed=0.0, age=None,
         zero=True, dt=0.05):
    m.update(m.time_s + dt, dt, np.asarray(robot, dtype=float), np.asarray(members, dtype=float).reshape(-1, 2),
             set(contacts), others_xy=np.asarray(others, dtype=float).reshape(-1, 2),
             leaver_xy=np.asarray(leavers, dtype=float).reshape(-1, 2), robot_speed=speed, data_age_s=age,
             command_zero=zero)


def test_min_person_distance_counts_strangers_and_stranger_intrusion_time():
    m = EpisodeMetrics()
    for _ in range(10):
        step(m, [0, 0], [[2.0, 0]], others=[[0.3, 0]])
    for _ in range(10):
        step(m, [0, 0], [[2.0, 0]], others=[[1.0, 0]])
    r = m.result([])
    assert r["min_person_distance_m"] == pytest.approx(0.3) and r["min_member_distance_m"] == pytest.approx(2.0)
    assert r["stranger_intrusion_s"] == pytest.approx(0.5) and r["intimate_intrusion_s"] == 0.0
    assert EpisodeMetrics().result([])["min_person_distance_m"] is None


def test_collisions_split_by_robot_speed_and_newcomers():
    m = EpisodeMetrics(newcomers=frozenset({"person7"}))
    step(m, [0, 0], [[1, 0]], contacts={"person1"}, speed=0.3)
    step(m, [0, 0], [[1, 0]], contacts={"person1"}, speed=0.0)  # still touching: not a new contact
    step(m, [0, 0], [[1, 0]])
    step(m, [0, 0], [[1, 0]], contacts={"person7"}, speed=0.05)  # 0.05 is not above 0.05: at rest
    r = m.result([])
    assert r["collisions_moving"] == 1 and r["collisions_at_rest"] == 1 and r["collision_count"] == 2
    assert r["failure_labels"] == ["hit_newcomer", "collided"]


def test_intrusion_inside_the_hull_or_near_a_member():
    assert inside_group(np.array([0.5, 0.2]), np.array([[0, 0], [1, 0], [0.5, 1]]))
    assert not inside_group(np.array([1.5, 0.2]), np.array([[0, 0], [1, 0], [0.5, 1]]))
    assert inside_group(np.array([0.5, 0.3]), np.array([[0, 0], [1, 0]]))  # between a pair
    assert not inside_group(np.array([0.5, 0.6]), np.array([[0, 0], [1, 0]]))
    assert not inside_group(np.array([1.3, 0.0]), np.array([[0, 0], [1, 0]]))  # beyond the pair's end
    assert inside_group(np.array([1.0, 0.2]), np.array([[0, 0], [1, 0], [2, 0]]))  # collinear: a segment
    assert len(convex_hull(np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]]))) == 4
    m = EpisodeMetrics()
    step(m, [5, 5], [[0, 0], [4, 0], [2, 4]])
    assert m.result([])["failure_labels"] == [] and m.group_intrusion_s == 0
    step(m, [2, 1], [[0, 0], [4, 0], [2, 4]])  # inside, 2 m from everyone
    step(m, [4.3, 0], [[0, 0], [4, 0], [2, 4]])  # outside, 0.3 m from a member
    r = m.result([])
    assert r["group_intrusion_s"] == pytest.approx(0.1) and r["failure_labels"] == ["intruded"]


def test_followed_leaver_and_lost_group_at_the_end():
    m = EpisodeMetrics()
    step(m, [0, 0], [[1, 0]], others=[[3, 0]], leavers=[[3, 0]])
    assert m.failure_labels() == []
    step(m, [3, 0], [[1, 0]], others=[[3.5, 0]], leavers=[[3.5, 0]])
    assert m.failure_labels() == ["followed_leaver"]
    m = EpisodeMetrics()
    step(m, [0, 0], [[5.5, 0]])
    assert m.failure_labels() == ["lost_group"]  # more than 5 m away at the end
    m = EpisodeMetrics()
    step(m, [0, 0], [[1.0, 0]])
    truth = frozenset({1, 2})
    for k in range(60):
        m.add_belief(0.1 * k, frozenset({1}) if k < 5 else frozenset({9}), truth)
    assert m.failure_labels() == ["lost_group"]  # the belief named nobody true for the last 5 s


def test_lagged_and_collided_labels_follow_lag_and_collision():
    m = EpisodeMetrics()
    feed(m, [3.0] * 110, contacts={5: {"wall"}})
    assert m.result([])["failure_labels"] == ["lagged", "collided"]


def test_stale_stop_time_from_stale_until_the_command_is_zero():
    m = EpisodeMetrics()
    for k in range(40):  # data stops at t = 0.5 s; stale from 1.0 s; the command is zero from 1.4 s
        t = 0.05 * (k + 1)
        step(m, [0, 0], [[1, 0]], age=max(0.0, t - 0.5), zero=t >= 1.4 - 1e-9)
    for _ in range(10):  # fresh again
        step(m, [0, 0], [[1, 0]], age=0.0, zero=False)
    r = m.result([])
    assert r["stale_stop_s"] == pytest.approx(0.4) and r["stale_s"] == pytest.approx(1.0)
    m = EpisodeMetrics()
    for k in range(30):  # stale from 0.5 s to the end, never stopped: the whole stretch
        step(m, [0, 0], [[1, 0]], age=0.05 * (k + 1), zero=False)
    assert m.result([])["stale_stop_s"] == pytest.approx(1.0)
    assert EpisodeMetrics().result([])["stale_stop_s"] is None
