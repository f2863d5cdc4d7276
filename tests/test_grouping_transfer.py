"""Group identification beyond the sequences it was chosen on (issue 11).

The baselines every change is held against (the plain threshold detector, everyone alone),
the shipped defaults against them on both ETH sequences, and a dense synthetic crowd
(``crowd_helpers``) in which independent walkers must not chain into groups while real
groups walking through it are still found.
"""

from __future__ import annotations

import pytest
from crowd_helpers import crowd_scene
from eth_data import DATA
from reasoning_helpers import walking_track

from bt_companion.model import RobotState, Scene, Track
from bt_companion.reasoning.gmitre import GroupScore, score_window
from bt_companion.reasoning.grouping import partition, singletons_partition, threshold_partition

CROWD_SEEDS = range(20)


def scene_of(*tracks: Track, t: float = 10.0) -> Scene:
    return Scene(t=t, robot=RobotState(t=t, x=0.0, y=-30.0, yaw=0.0), tracks=tracks)


def test_threshold_detector_links_close_pairs_of_one_velocity_and_chains_them():
    a = walking_track(1, 10.0, 0.0, 1.0, 0.0)
    b = walking_track(2, 10.0, 1.8, 1.0, 0.0)  # 1.8 m from a: linked (<= 2 m, same velocity)
    c = walking_track(3, 10.0, 3.6, 1.0, 0.0)  # 1.8 m from b, 3.6 m from a: chained in by b
    d = walking_track(4, 10.0, -1.0, 1.0, 0.9)  # 1 m from a, but 0.9 m/s apart sideways
    e = walking_track(5, 10.0, 30.0, 1.0, 0.0)
    parts = threshold_partition(scene_of(a, b, c, d, e), window_s=3.2)
    assert sorted(map(sorted, parts)) == [[1, 2, 3], [4], [5]]
    assert threshold_partition(scene_of(), window_s=3.2) == []


def test_singletons_partition_is_everyone_alone():
    tracks = [walking_track(i, 10.0, float(i), 1.0, 0.0) for i in range(1, 4)]
    assert sorted(map(sorted, singletons_partition(scene_of(*tracks)))) == [[1], [2], [3]]


@pytest.mark.slow
@pytest.mark.skipif(not (DATA / "seq_eth" / "obsmat.txt").exists(), reason="ETH data not available")
@pytest.mark.parametrize("seq", ["seq_eth", "seq_hotel"])
def test_shipped_defaults_beat_the_threshold_detector_and_the_floor(seq):
    from bt_companion.commands.eval_groups import score_method
    from bt_companion.reasoning.ethucy import read_groups, read_obsmat

    obs = read_obsmat(DATA / seq / "obsmat.txt")
    groups = read_groups(DATA / seq / "groups.txt", known_ids=set(obs.person_ids()))
    shipped = score_method("partition", obs, groups, 3.2, 1.6)
    threshold = score_method("threshold", obs, groups, 3.2, 1.6)
    assert shipped.score.f1 > threshold.score.f1 + 0.05, (shipped.score.f1, threshold.score.f1)
    assert shipped.score.f1 > shipped.floor.f1 + 0.1


def test_a_dense_crowd_of_independent_walkers_forms_no_group_of_more_than_two():
    for seed in CROWD_SEEDS:  # 40 walkers in 20 m x 10 m (0.2 people/m^2), two opposite streams
        scene, _ = crowd_scene(seed, group_sizes=())
        sizes = sorted(len(g) for g in partition(scene))
        assert sizes[-1] <= 2, f"seed {seed}: predicted group sizes {sizes}"


def test_groups_walking_through_the_crowd_are_found_and_strangers_kept_out():
    whole = exact = total = 0
    ours, plain = GroupScore(), GroupScore()
    for seed in CROWD_SEEDS:  # the 40 walkers and 6 groups of 2-5 among them
        scene, truth = crowd_scene(seed)
        pred = partition(scene)
        holder = {i: g for g in pred for i in g}
        for g in (g for g in truth if len(g) > 1):
            total += 1
            whole += len({holder[i] for i in g}) == 1
            exact += holder[next(iter(g))] == g
        ours = ours + score_window(truth, pred)
        plain = plain + score_window(truth, threshold_partition(scene, window_s=3.2))
    assert whole / total >= 0.9, f"{whole}/{total} true groups kept whole"
    assert exact / total >= 0.7, f"{exact}/{total} true groups found exactly (no stranger taken in)"
    assert ours.f1 > plain.f1 + 0.2  # the threshold detector chains the crowd together
