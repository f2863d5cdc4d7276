"""The geometric reasoner's scene partition: pair statistics, the cost rule and the clustering."""

from __future__ import annotations

import numpy as np
import pytest
from reasoning_helpers import walking_track

from bt_companion.model import RobotState, Scene, Track
from bt_companion.reasoning.geometric import ETH_PARTITION, GeometricReasoner
from bt_companion.reasoning.grouping import PartitionParams, cluster, pair_cost, pair_stats, partition, resample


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
