"""G-MITRE and exact-group F1 on hand-computed examples, the ETH/UCY reader and windows."""

from __future__ import annotations

import numpy as np
import pytest

from bt_companion.errors import UserError
from bt_companion.reasoning.ethucy import read_groups, read_obsmat
from bt_companion.reasoning.gmitre import GroupScore, gmitre, mitre_links, score_window, with_counterparts
from bt_companion.reasoning.groups_eval import causal_velocity, iter_windows, truth_partition


def test_plain_mitre_hand_computed():
    # Vilain et al.: key {1,2,3,4} split by the response into {1,2},{3},{4}: 3 parts,
    # 4 - 3 = 1 correct link of 3 needed.
    c = mitre_links([{1, 2, 3, 4}], [{1, 2}, {3}, {4}])
    assert (c.correct, c.needed) == (1, 3)
    # Elements the response lacks count as parts of their own.
    c = mitre_links([{1, 2, 3}], [{1, 2}])
    assert (c.correct, c.needed) == (1, 2)
    assert mitre_links([{5}], [{5}]).needed == 0  # singletons need no links in plain MITRE


def test_counterparts():
    aug = with_counterparts([{1, 2}, {3}])
    assert frozenset({(1, False), (2, False)}) in aug
    assert frozenset({(3, False), (3, True)}) in aug
    assert frozenset({(1, True)}) in aug and frozenset({(2, True)}) in aug
    assert len(aug) == 4


def test_gmitre_hand_computed_example():
    truth = [{1, 2, 3}, {4}, {5}]
    pred = [{1, 2}, {3, 4}, {5}]
    # Recall (key = truth + counterparts): {1,2,3} in 2 parts -> 1 of 2; {4,4'} split by
    # {3,4},{4'} -> 0 of 1; {5,5'} intact -> 1 of 1: 2/4.
    # Precision (key = prediction): {1,2} -> 1 of 1; {3,4} -> 0 of 1; {5,5'} -> 1 of 1: 2/3.
    p, r, f = gmitre(truth, pred)
    assert r == pytest.approx(0.5)
    assert p == pytest.approx(2 / 3)
    assert f == pytest.approx(4 / 7)


def test_gmitre_perfect_and_singletons():
    truth = [{1, 2}, {3}, {4, 5, 6}]
    assert gmitre(truth, truth) == pytest.approx((1.0, 1.0, 1.0))
    # All singletons: recall = singles right / all links = 1 / (1 + 1 + 2); precision: every
    # predicted singleton pair {i, i'} is split unless i is truly alone: 1 / 6.
    p, r, f = gmitre(truth, [{i} for i in range(1, 7)])
    assert r == pytest.approx(1 / 4)
    assert p == pytest.approx(1 / 6)
    assert f == pytest.approx(2 * (1 / 4) * (1 / 6) / (1 / 4 + 1 / 6))


def test_exact_group_f1_and_accumulation():
    s = score_window([{1, 2}, {3, 4, 5}, {6}], [{1, 2}, {3, 4}, {5}, {6}])
    assert (s.exact_hits, s.predicted_groups, s.true_groups) == (1, 2, 2)
    assert s.exact_f1 == pytest.approx(0.5)
    s2 = score_window([{7, 8}], [{7, 8}])
    total = s + s2
    assert total.windows == 2 and total.exact_hits == 2
    # Micro accumulation: sums of links, not a mean of ratios.
    assert total.recall == pytest.approx((s.recall_correct + s2.recall_correct) / (s.recall_needed + s2.recall_needed))
    assert GroupScore().f1 == 1.0  # nothing to get wrong


def test_score_window_rejects_mismatched_people_and_non_partitions():
    with pytest.raises(ValueError, match="different people"):
        score_window([{1, 2}], [{1}, {3}])
    with pytest.raises(ValueError, match="not a partition"):
        score_window([{1, 2}], [{1, 2}, {2}])


OBSMAT = """\
   1.0 1.0 0.0 0 0.0 1.0 0 0.0
   1.0 2.0 0.0 0 0.8 1.0 0 0.0
   7.0 1.0 0.4 0 0.0 1.0 0 0.0
   7.0 2.0 0.4 0 0.8 1.0 0 0.0
  13.0 1.0 0.8 0 0.0 1.0 0 0.0
  13.0 3.0 5.0 0 5.0 -1.0 0 0.0
"""


def test_read_obsmat_and_frame_step(tmp_path):
    p = tmp_path / "obsmat.txt"
    p.write_text(OBSMAT)
    o = read_obsmat(p)
    assert o.frame_step == 6 and o.seconds_per_frame == pytest.approx(0.4 / 6)
    assert o.person_ids() == [1, 2, 3]
    # columns: x is column 3, y is column 5 (z unused), vx column 6, vy column 8
    k = int(np.flatnonzero((o.frames == 1) & (o.ids == 2))[0])
    assert tuple(o.xy[k]) == (0.0, 0.8) and tuple(o.vxy[k]) == (1.0, 0.0)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("1 2 3\n", r"obsmat.txt:1: expected 8 columns"),
        ("1 1 0 0 0 0 0 0\n1 x 0 0 0 0 0 0\n", r"obsmat.txt:2: not a number"),
        ("1.5 1 0 0 0 0 0 0\n", r"obsmat.txt:1: frame and id must be integers"),
        ("1 1 0 0 0 0 0 0\n1 1 0 0 0 0 0 0\n", r"person 1 appears twice in frame 1"),
        ("", r"no observations"),
    ],
)
def test_read_obsmat_errors_name_file_and_line(tmp_path, text, match):
    p = tmp_path / "obsmat.txt"
    p.write_text(text)
    with pytest.raises(UserError, match=match):
        read_obsmat(p)


def test_read_obsmat_missing_file(tmp_path):
    with pytest.raises(UserError, match="cannot read obsmat"):
        read_obsmat(tmp_path / "nope.txt")


def test_read_groups_merges_overlaps_and_drops_short_lines(tmp_path):
    p = tmp_path / "groups.txt"
    p.write_text(" 5 4\n 241 242 238 238\n 242 241\n \n 9\n 238 237\n")
    assert read_groups(p) == [frozenset({4, 5}), frozenset({237, 238, 241, 242})]


def test_read_groups_errors(tmp_path):
    p = tmp_path / "groups.txt"
    p.write_text("1 2\n3 x\n")
    with pytest.raises(UserError, match=r"groups.txt:2: IDs must be integers"):
        read_groups(p)
    p.write_text("1 2\n3 99\n")
    with pytest.raises(UserError, match=r"groups.txt:2: ID\(s\) \[99\] do not occur"):
        read_groups(p, known_ids={1, 2, 3})


def test_windows_and_truth(tmp_path):
    p = tmp_path / "obsmat.txt"
    p.write_text(OBSMAT)
    o = read_obsmat(p)
    wins = list(iter_windows(o, window_s=0.8, stride_s=0.4))  # 2 annotations, step 1
    assert [(w.start_frame, w.end_frame) for w in wins] == [(1, 7), (7, 13), (13, 19)]
    assert wins[0].scene.track_ids == {1, 2} and wins[1].scene.track_ids == {1, 2, 3}
    tr = wins[0].scene.track(1)
    assert tr.history.shape == (2, 3) and tr.history[-1, 1] == pytest.approx(0.4)
    # History reaching back further than the window never adds people or looks ahead.
    long = list(iter_windows(o, window_s=0.4, stride_s=0.4, history_s=1.2))
    w13 = next(w for w in long if w.start_frame == 13)
    assert w13.scene.track_ids == {1, 3}
    assert w13.scene.track(1).history.shape == (3, 3)
    assert truth_partition([1, 2, 3], [frozenset({1, 2})]) == [frozenset({1, 2}), frozenset({3})]


def _reference_gmitre(truth: list[set[int]], pred: list[set[int]]) -> tuple[float, float]:
    """An independent G-MITRE (Solera et al.): counterparts as negative IDs, and a key group's
    misses counted as the fewest response groups whose union covers it, minus one."""
    from itertools import combinations

    def augment(parts: list[set[int]]) -> list[set[int]]:
        out: list[set[int]] = []
        for g in parts:
            if len(g) == 1:
                out.append(set(g) | {-(next(iter(g)) + 1)})
            else:
                out.append(set(g))
                out.extend({-(i + 1)} for i in g)
        return out

    def mitre(key: list[set[int]], resp: list[set[int]]) -> tuple[int, int]:
        correct = needed = 0
        for s in key:
            needed += len(s) - 1
            for k in range(1, len(resp) + 1):
                if any(s <= set().union(*c) for c in combinations(resp, k)):
                    correct += len(s) - k
                    break
        return correct, needed

    ta, pa = augment(truth), augment(pred)
    rc, rn = mitre(ta, pa)
    pc, pn = mitre(pa, ta)
    return pc / pn, rc / rn


def test_gmitre_matches_an_independent_reference_on_random_partitions():
    rng = np.random.default_rng(7)
    for _ in range(60):
        n = int(rng.integers(1, 8))
        people = list(range(n))
        truth: dict[int, set[int]] = {}
        pred: dict[int, set[int]] = {}
        for i in people:
            truth.setdefault(int(rng.integers(0, n)), set()).add(i)
            pred.setdefault(int(rng.integers(0, n)), set()).add(i)
        t, p = list(truth.values()), list(pred.values())
        ref_p, ref_r = _reference_gmitre(t, p)
        got_p, got_r, _ = gmitre(t, p)
        assert got_p == pytest.approx(ref_p) and got_r == pytest.approx(ref_r)


def test_window_velocity_never_reads_past_the_window(tmp_path):
    # obsmat's vx vy are central differences: at a window's last frame they depend on the
    # next frame. The scene's velocity must come from the history alone.
    rows = [
        "1 1 0.0 0 0.0 9.0 0 9.0",
        "7 1 0.4 0 0.0 9.0 0 9.0",  # moved 0.4 m in x in 0.4 s: 1 m/s backward difference
        "13 1 5.0 0 5.0 9.0 0 9.0",
        "13 2 2.0 0 2.0 9.0 0 9.0",  # seen once in its window: no observed motion
    ]
    p = tmp_path / "obsmat.txt"
    p.write_text("\n".join(rows) + "\n")
    o = read_obsmat(p)
    w = next(iter_windows(o, window_s=0.8, stride_s=0.8))
    assert (w.start_frame, w.end_frame) == (1, 7)
    tr = w.scene.track(1)
    assert (tr.vx, tr.vy) == pytest.approx((1.0, 0.0))
    w2 = next(w for w in iter_windows(o, window_s=0.4, stride_s=0.4) if w.start_frame == 13)
    assert (w2.scene.track(2).vx, w2.scene.track(2).vy) == (0.0, 0.0)
    assert causal_velocity(np.array([[0.0, 1.0, 2.0]])) == pytest.approx([0.0, 0.0])
