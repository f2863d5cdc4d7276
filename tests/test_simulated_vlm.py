"""The simulated VLM: the paper's presets, answers from the ground truth, failures the way VLMs fail.

Its replies are text read by the same VlmReasoner (prompts, strict parsing) as a real backend's;
these tests hold it to its accuracy, its latency models and its refusal to run without a sim.
"""

from __future__ import annotations

import numpy as np
import pytest
from reasoning_helpers import group_scene

from bt_companion.clock import ManualClock
from bt_companion.errors import ConfigError
from bt_companion.model import Group
from bt_companion.reasoning.profiles import GroupSizeLatency, LatencyModel, build_reasoner, resolve_profile
from bt_companion.reasoning.service import ReasonerService
from bt_companion.reasoning.worker import QuestionChannel
from bt_companion.sim.runner import run_episode
from bt_companion.sim.simulated_vlm import PAPER_ACCURACY
from bt_companion.space import build_space

TRUE_GROUP = frozenset({1, 2, 3})


class FakeTruth:
    """Members 1, 2 and 3 of group_scene are the companions."""

    def __init__(self, seed: int = 0) -> None:
        self.seed = seed

    def companion_tracks(self, tracks: tuple) -> frozenset[int]:
        return frozenset(tr.id for tr in tracks if tr.id in TRUE_GROUP)


def _profile(**options: object):
    return resolve_profile({"reasoners": {"vlm": {"backend": "simulated", **options}}}, "vlm")


def _reasoner(seed: int = 0, **options: object):
    return build_reasoner(_profile(**options), truth=FakeTruth(seed))


def test_presets_set_the_papers_accuracy_and_latency_and_explicit_values_win() -> None:
    flash = _profile(preset="gemini-2.5-flash")
    assert isinstance(flash.latency, LatencyModel) and flash.latency.dist == "lognormal"
    assert flash.latency.mean_s == pytest.approx(2.97) and flash.deadline_s > 3 * 2.97
    assert _reasoner(preset="gemini-2.5-flash").backend.accuracy == PAPER_ACCURACY["gemini-2.5-flash"] == 0.98
    assert _reasoner(preset="qwen2.5-vl-7b", accuracy=0.5).backend.accuracy == 0.5
    assert _profile(preset="gpt-4.1", latency=0.5).latency.mean_s == 0.5
    assert _profile(accuracy=0.9).latency is None and _reasoner(accuracy=0.9).backend.accuracy == 0.9
    sizes = _profile(preset="paper-group-size").latency
    assert isinstance(sizes, GroupSizeLatency)
    assert [round(sizes.mean_for(n), 2) for n in (3, 5, 7, 9, 12, 20)] == [1.07, 1.37, 1.67, 2.11, 2.77, 2.77]
    assert _reasoner(preset="paper-group-size").backend.accuracy == 0.89  # the paper's model for that study


@pytest.mark.parametrize(("options", "message"), [
    ({"preset": "gpt-5"}, r"config reasoners\.vlm: preset"),
    ({"accuracy": 1.5}, r"config reasoners\.vlm: accuracy"),
    ({"failures": "sometimes"}, r"config reasoners\.vlm: failures"),
    ({"acuracy": 0.9}, r"did you mean 'accuracy'"),
])
def test_bad_options_are_one_line_errors_naming_the_profile(options: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        _profile(**options)


def test_it_is_refused_where_there_is_no_ground_truth() -> None:
    with pytest.raises(ConfigError, match=r"config reasoners\.vlm: backend 'simulated' .* runs only in the sim"):
        build_reasoner(_profile(preset="gpt-4.1"))
    with pytest.raises(ConfigError, match="runs only in the sim"):
        ReasonerService(_profile(preset="gpt-4.1"), ManualClock(0.0))


def _shares(reasoner, n: int = 400) -> tuple[float, float, float]:
    """Shares of the group answers that are right, wrong but well-formed, and rejected by the parser."""
    scene = group_scene(10.0)
    right = wrong = rejected = 0
    for _ in range(n):
        answer = reasoner.identify_group(scene, None)
        if not answer.ok:
            rejected += 1
        elif answer.group.members == TRUE_GROUP:
            right += 1
        else:
            wrong += 1
    return right / n, wrong / n, rejected / n


def test_answers_are_right_at_the_configured_rate_and_fail_as_vlms_do() -> None:
    assert _shares(_reasoner(accuracy=1.0)) == (1.0, 0.0, 0.0)
    right, wrong, rejected = _shares(_reasoner(accuracy=0.7))
    assert right == pytest.approx(0.7, abs=0.06) and wrong > 0.08 and rejected > 0.08  # mixed: both kinds
    assert _shares(_reasoner(accuracy=0.0, failures="wrong"))[1] == 1.0  # well-formed, wrong
    assert _shares(_reasoner(accuracy=0.0, failures="garbage"))[2] == 1.0  # the parser refuses every one
    junk = _reasoner(accuracy=0.0, failures="garbage")
    _shares(junk, n=50)
    assert sum(junk.rejections.counts.values()) == 50  # each refusal counted, by the parser's reason


def test_the_cell_is_the_one_beside_the_group_and_wrong_ones_are_refused_or_out_of_place() -> None:
    scene = group_scene(10.0)
    group = Group(members=TRUE_GROUP, t=scene.t)
    space = build_space(scene, group)
    right = _reasoner(accuracy=1.0).select_cell(scene, group, space, None)
    assert right.ok and space.is_safe(right.cell.row, right.cell.col)
    wrong = [_reasoner(seed=s, accuracy=0.0).select_cell(scene, group, space, None) for s in range(30)]
    # unsafe or out-of-grid cells and garbage are refused by the parser; a far cell is safe but far
    assert any(not a.ok for a in wrong) and all(
        not a.ok or np.hypot(a.cell.x - right.cell.x, a.cell.y - right.cell.y) > 0.0 for a in wrong)


def test_draws_repeat_for_a_seed_and_differ_between_episodes() -> None:
    def run(seed: int) -> list[bool]:
        reasoner = _reasoner(seed=seed, accuracy=0.5)
        return [reasoner.identify_group(group_scene(10.0), None).ok for _ in range(60)]

    assert run(3) == run(3)
    assert run(3) != run(4)


def test_the_group_size_latency_grows_with_the_group_asked_about() -> None:
    clock = ManualClock(0.0)
    latency = GroupSizeLatency(cv=0.0)  # no spread: the release time is the mean

    def release_after(members: frozenset[int]) -> float:
        ch = QuestionChannel(lambda *_: None, clock, name="g", deadline_s=10.0, max_age_s=5.0, latency=latency,
                             inline=True)
        ch.submit(group_scene(0.0), Group(members=members, t=0.0))
        return ch._in_flight.release_t  # type: ignore[union-attr]

    assert release_after(frozenset(range(3))) == pytest.approx(1.07)
    assert release_after(frozenset(range(12))) == pytest.approx(2.77)


@pytest.mark.slow
def test_in_the_loop_a_slow_vlm_steers_most_ticks_and_garbage_steers_none() -> None:
    flash = {"reasoners": {"vlm": {"backend": "simulated", "preset": "gemini-2.5-flash"}}}
    r = run_episode("s3_member_leaves", "companion", seed=0, config=flash, duration_s=30.0)
    assert r["success"] and not r["collision"]
    assert r["vlm_steered_frac"] >= 0.7 and r["reasoner_latency_s"] == pytest.approx(2.97, rel=0.3)
    assert r["group_id_accuracy"] >= 0.95  # the leaver dropped: by the answers and the evidence
    junk = {"reasoners": {"vlm": {"backend": "simulated", "accuracy": 0.0, "failures": "garbage", "latency": 1.0}}}
    g = run_episode("s3_member_leaves", "companion", seed=0, config=junk, duration_s=30.0)
    assert g["vlm_steered_frac"] == 0.0 and g["fallback_s"] >= 29.0  # every answer refused: the fallback drives
    assert g["success"] and not g["collision"]


@pytest.mark.slow
def test_a_run_with_the_simulated_vlm_replays_identically(tmp_path) -> None:
    from bt_companion.commands.replay import replay

    config = {"reasoners": {"vlm": {"backend": "simulated", "accuracy": 0.5, "latency": 2.77}}}
    log = tmp_path / "decisions.jsonl"
    run_episode("s3_member_leaves", "companion", seed=2, config=config, duration_s=20.0, decisions=log)
    assert replay(log)["identical"]
