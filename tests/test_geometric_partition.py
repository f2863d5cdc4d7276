"""The geometric reasoner's scene partition: pair statistics, the cost rule and the clustering."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from reasoning_helpers import walking_track

from bt_companion.model import RobotState, Scene, Track
from bt_companion.reasoning.geometric import ETH_PARTITION, GeometricReasoner
from bt_companion.reasoning.grouping import (
    PartitionParams,
    apply_hysteresis,
    cluster,
    grow,
    grow_threshold,
    pair_cost,
    pair_stats,
    partition,
    partition_cost,
    resample,
)


def scene_of(*tracks: Track, t: float = 10.0) -> Scene:
    return Scene(t=t, robot=RobotState(t=t, x=0.0, y=-30.0, yaw=0.0), tracks=tracks)


P = PartitionParams(window_s=4.0)


def test_pair_stats_hand_computed():
    # Two people abreast 0.8 m apart walking +x at 1 m/s, identical velocities.
    a = walking_track(1, 10.0, 0.0, 1.0, 0.0)
    b = walking_track(2, 10.0, 0.8, 1.0, 0.0)
    st = pair_stats(scene_of(a, b), P)
    assert st.distance[0, 1] == pytest.approx(0.8)
    assert st.lateral[0, 1] == pytest.approx(0.8)
    assert st.longitudinal[0, 1] == pytest.approx(0.0, abs=1e-9)
    assert st.dvel[0, 1] == pytest.approx(0.0, abs=1e-9)
    assert st.speed[0, 1] == pytest.approx(1.0)
    assert st.overlap_s[0, 1] == pytest.approx(4.0)
    # cost = lon / longitudinal_scale + lat / lateral_scale + dv / velocity_scale
    cost = pair_cost(st, P)
    assert cost[0, 1] == pytest.approx(0.8 / P.lateral_scale_m)
    assert cost[0, 0] == 0.0


def test_velocities_over_a_baseline_resist_10hz_noise():
    # 3 cm position noise at 10 Hz: neighbouring differences would give ~0.4 m/s of noise.
    rng = np.random.default_rng(0)
    ts = np.arange(6.0, 10.0 + 1e-9, 0.1)
    tracks = []
    for i, y in ((1, 0.0), (2, 0.7)):
        xy = np.column_stack([1.1 * ts, np.full_like(ts, y)]) + rng.normal(0, 0.03, (len(ts), 2))
        tracks.append(Track(id=i, t=10.0, x=xy[-1, 0], y=xy[-1, 1], vx=1.1, vy=0.0,
                            history=np.column_stack([ts, xy])))
    st = pair_stats(scene_of(*tracks), P)
    assert st.dvel[0, 1] < 0.15
    assert st.speed[0, 1] == pytest.approx(1.1, abs=0.1)


def test_one_behind_the_other_is_longitudinal():
    a = walking_track(1, 10.0, 0.0, 1.0, 0.0)
    b = walking_track(2, 8.5, 0.0, 1.0, 0.0)
    st = pair_stats(scene_of(a, b), P)
    assert st.longitudinal[0, 1] == pytest.approx(1.5)
    assert st.lateral[0, 1] == pytest.approx(0.0, abs=1e-9)


def test_resample_marks_only_observed_span():
    a = walking_track(1, 10.0, 0.0, 1.0, 0.0, history_s=1.0)  # seen for the last second only
    grid, pos, _, valid = resample((a,), 6.0, 10.0, 0.2)
    assert valid[0].sum() == 6  # 9.0 .. 10.0
    assert pos[0, -1] == pytest.approx([10.0, 0.0])
    assert grid[-1] == pytest.approx(10.0)


def test_walkers_together_vs_passer_by():
    a = walking_track(1, 10.0, 0.0, 1.2, 0.0)
    b = walking_track(2, 10.1, 0.7, 1.2, 0.0)
    c = walking_track(3, 10.5, 1.5, -1.2, 0.0)  # oncoming, passing right beside them now
    d = walking_track(4, 30.0, 10.0, 0.0, 1.0)
    parts = partition(scene_of(a, b, c, d), P)
    assert sorted(map(sorted, parts)) == [[1, 2], [3], [4]]


def test_strangers_in_one_stream_are_not_a_group():
    # Same velocity, one 2.5 m behind the other: a stream, not companions.
    a = walking_track(1, 10.0, 0.0, 1.3, 0.0)
    b = walking_track(2, 7.5, 0.2, 1.3, 0.0)
    parts = GeometricReasoner().partition(scene_of(a, b))
    assert sorted(map(sorted, parts)) == [[1], [2]]


def test_standing_people_are_not_linked_by_the_eth_parameters():
    a = walking_track(1, 3.0, 0.0, 0.0, 0.0)
    b = walking_track(2, 3.5, 0.0, 0.0, 0.0)
    assert len(partition(scene_of(a, b), ETH_PARTITION)) == 2
    assert len(partition(scene_of(a, b), PartitionParams(standing_distance_m=1.0))) == 1


def test_cluster_guard_stops_chains():
    # A-B and B-C linked, A-C strangers: the average-linkage guard keeps A and C apart.
    inf = np.inf
    cost = np.array([[0.0, 0.5, inf], [0.5, 0.0, 0.6], [inf, 0.6, 0.0]])
    assert sorted(map(sorted, cluster(cost, merge_mean_cost=1.0))) == [[0, 1], [2]]
    # With pure single linkage (guard off) the chain forms one group.
    assert sorted(map(sorted, cluster(cost, merge_mean_cost=2.01))) == [[0, 1, 2]]


def test_partition_covers_everyone_once_and_empty_scene():
    rng = np.random.default_rng(3)
    tracks = tuple(
        walking_track(i, *rng.uniform(-10, 10, 2), *rng.uniform(-1.3, 1.3, 2)) for i in range(1, 25)
    )
    parts = partition(scene_of(*tracks), ETH_PARTITION)
    ids = [i for p in parts for i in p]
    assert sorted(ids) == list(range(1, 25))
    assert partition(scene_of(), ETH_PARTITION) == []


def test_track_without_history_uses_its_velocity():
    a = Track(id=1, t=10.0, x=0.0, y=0.0, vx=1.0, vy=0.0)
    b = Track(id=2, t=10.0, x=0.0, y=0.7, vx=1.0, vy=0.0)
    parts = partition(scene_of(a, b), ETH_PARTITION)
    assert sorted(map(sorted, parts)) == [[1, 2]]


def test_distance_std_term_penalises_changing_spacing():
    # b keeps 0.8 m beside a; c starts 0.8 m beside and drifts out to 2.0 m (same mean speed).
    a = walking_track(1, 10.0, 0.0, 1.0, 0.0)
    b = walking_track(2, 10.0, 0.8, 1.0, 0.0)
    c = walking_track(3, 10.0, 2.0, 1.0, 0.3)
    p = PartitionParams(window_s=4.0, distance_std_scale_m=0.5)
    st = pair_stats(scene_of(a, b, c), p)
    assert st.distance_std[0, 1] == pytest.approx(0.0, abs=1e-9)
    # Lateral offset grows linearly 0.8 -> 2.0 over the 21 samples: std of a uniform ramp.
    ramp = np.linspace(0.8, 2.0, 21)
    assert st.distance_std[0, 2] == pytest.approx(ramp.std(), rel=1e-6)
    base = pair_cost(st, p)
    on = partition_cost(st, p)
    assert on[0, 1] == pytest.approx(base[0, 1])
    assert on[0, 2] == pytest.approx(base[0, 2] + ramp.std() / 0.5)
    # The companion logic's link cost (pair_cost) does not carry the term.
    assert np.array_equal(base, pair_cost(st, replace(p, distance_std_scale_m=0.0)))
    assert np.array_equal(partition_cost(st, replace(p, distance_std_scale_m=0.0)), base)


def test_grow_lets_a_group_absorb_a_looser_member_but_not_a_pair():
    inf = np.inf
    # 0-1-2 a tight group; 3 links to 2 at 1.15 (too loose for a pair, fine for a triple).
    cost = np.array(
        [
            [0.0, 0.4, 0.5, 1.6],
            [0.4, 0.0, 0.4, 1.5],
            [0.5, 0.4, 0.0, 1.15],
            [1.6, 1.5, 1.15, 0.0],
        ]
    )
    p = PartitionParams(grow_cost=1.0, grow_cost_per_member=0.2, grow_cost_max=1.3, grow_mean_cost=1.6)
    parts = grow(cost, cluster(cost, 1.6), p)
    assert sorted(map(sorted, parts)) == [[0, 1, 2, 3]]
    # A pair's threshold is grow_cost (1.0 here): the same loose link does not join a pair.
    pair = np.array([[0.0, 0.4, 1.15], [0.4, 0.0, 1.5], [1.15, 1.5, 0.0]])
    assert sorted(map(sorted, grow(pair, cluster(pair, 1.6), p))) == [[0, 1], [2]]
    # Off (grow_cost 1, nothing per member): the strict clustering stands.
    off = PartitionParams(grow_cost=1.0, grow_cost_per_member=0.0)
    assert sorted(map(sorted, grow(cost, cluster(cost, 1.6), off))) == [
        [0, 1, 2],
        [3],
    ]
    # The mean guard: a loose link to one member is not enough when the rest are strangers.
    guarded = cost.copy()
    guarded[3, :2] = guarded[:2, 3] = inf
    p_guard = PartitionParams(grow_cost=1.0, grow_cost_per_member=0.2, grow_cost_max=1.3, grow_mean_cost=1.6)
    assert sorted(map(sorted, grow(guarded, cluster(guarded, 1.6), p_guard))) == [[0, 1, 2], [3]]
    assert grow_threshold(2, p) == pytest.approx(1.0) and grow_threshold(9, p) == pytest.approx(1.3)


def test_grow_never_lets_a_bigger_cluster_join_a_smaller_one():
    # Pair {0,1} and triple {2,3,4}, linked loosely via 1-2: the pair may join the triple,
    # never the other way round, and the result is one group either way.
    n = 5
    cost = np.full((n, n), 1.8)
    np.fill_diagonal(cost, 0.0)
    for i, j in ((0, 1), (2, 3), (3, 4), (2, 4)):
        cost[i, j] = cost[j, i] = 0.3
    cost[1, 2] = cost[2, 1] = 1.1
    p = PartitionParams(grow_cost=1.05, grow_cost_per_member=0.1, grow_cost_max=1.3, grow_mean_cost=1.7)
    assert sorted(map(sorted, grow(cost, cluster(cost, 1.6), p))) == [[0, 1, 2, 3, 4]]
    # A stricter mean guard keeps them apart (mean of the 2x3 block is (1.1 + 5 * 1.8) / 6).
    strict = replace(p, grow_mean_cost=1.6)
    assert sorted(map(sorted, grow(cost, cluster(cost, 1.6), strict))) == [[0, 1], [2, 3, 4]]


def test_apply_hysteresis_discounts_only_pairs_grouped_before():
    cost = np.array([[0.0, 1.1, 1.2], [1.1, 0.0, 1.3], [1.2, 1.3, 0.0]])
    ids = [7, 8, 9]
    out = apply_hysteresis(cost, ids, [frozenset({7, 8}), frozenset({9})], 0.2)
    assert out[0, 1] == pytest.approx(1.1 * 0.8) and out[1, 0] == pytest.approx(1.1 * 0.8)
    assert out[0, 2] == 1.2 and out[1, 2] == 1.3 and np.all(np.diag(out) == 0.0)
    # Unknown people (new tracks) and off-switch leave the costs alone.
    assert np.array_equal(apply_hysteresis(cost, ids, [frozenset({1, 2})], 0.2), cost)
    assert np.array_equal(apply_hysteresis(cost, ids, [frozenset({7, 8})], 0.0), cost)


def loose_pair(t: float = 10.0) -> Scene:
    # Abreast 2.4 m apart, same velocity: cost 2.4 / 2.2 = 1.09, above 1 but below 1 / (1 - 0.2).
    return scene_of(walking_track(1, 10.0, 0.0, 1.2, 0.0, t), walking_track(2, 10.0, 2.4, 1.2, 0.0, t), t=t)


def test_hysteresis_keeps_an_established_pair_but_does_not_create_one():
    p = replace(ETH_PARTITION, hysteresis=0.2)
    cost = partition_cost(pair_stats(loose_pair(), p), p)
    assert 1.0 < cost[0, 1] < 1.0 / (1.0 - p.hysteresis)
    assert len(partition(loose_pair(), p)) == 2
    assert len(partition(loose_pair(), p, previous=[frozenset({1}), frozenset({2})])) == 2
    assert len(partition(loose_pair(), p, previous=[frozenset({1, 2})])) == 1
    assert len(partition(loose_pair(), replace(p, hysteresis=0.0), previous=[frozenset({1, 2})])) == 2


def test_reasoner_partition_remembers_only_the_past_of_one_sequence():
    r = GeometricReasoner()
    close = scene_of(walking_track(1, 10.0, 0.0, 1.2, 0.0), walking_track(2, 10.0, 0.8, 1.2, 0.0))
    assert len(r.partition(close)) == 1  # linked outright at t = 10
    assert len(r.partition(loose_pair(11.6))) == 1  # kept by the hysteresis
    assert len(r.partition(loose_pair(11.6))) == 1  # asking again at the same time: same answer
    # An earlier scene starts a new sequence: no memory, the loose pair alone is not linked.
    assert len(r.partition(loose_pair(5.0))) == 2
    # So does a gap longer than the lookback.
    r.partition(close)
    assert len(r.partition(loose_pair(10.0 + ETH_PARTITION.window_s + 1.0))) == 2
