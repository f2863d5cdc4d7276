"""Decision logs of sim episodes, and replaying an episode from one."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from bt_companion.commands.replay import replay
from bt_companion.decisions import read_decisions
from bt_companion.reasoning.replay import ReplayReasoner, outcomes_from_log
from bt_companion.sim.runner import run_episode

pytestmark = pytest.mark.slow
BIN = Path(sys.executable).parent
VLM_LIKE = {"reasoners": {"vlm": {"backend": "geometric", "latency": {"fixed_s": 1.0}, "period_s": 1.0}}}


class DropMember3:
    """A deterministic 'VLM' for the test: the geometric answer, with member 3 dropped after t=8 s."""

    def reasoner(self, profile, reasoner):
        return _Dropping(reasoner) if profile.name == "vlm" else reasoner

    def latency(self, profile, question, latency):
        return latency


class _Dropping:
    def __init__(self, inner):
        self.inner, self.name = inner, "dropping"

    def identify_group(self, scene, previous):
        import dataclasses

        from bt_companion.model import Group

        answer = self.inner.identify_group(scene, previous)
        if answer.group is not None and scene.t > 8.0:
            answer = dataclasses.replace(answer, group=Group(answer.group.members - {3}, answer.group.t))
        return answer

    def select_cell(self, *args):
        return self.inner.select_cell(*args)


def test_an_episode_writes_a_readable_log_with_its_header(tmp_path):
    r = run_episode("s3_member_leaves", "companion", 1, record_dir=tmp_path / "rec", duration_s=20.0)
    entries = read_decisions(tmp_path / "rec" / "decisions.jsonl")
    header = entries[0]
    assert header["kind"] == "episode" and header["scenario"] == "s3_member_leaves" and header["seed"] == 1
    kinds = {e["kind"] for e in entries}
    assert {"ask", "answer", "membership"} <= kinds
    left = [e for e in entries if e["kind"] == "membership"]
    assert left[0]["change"] == "left" and left[0]["ids"] == [3]
    assert r["decision_counts"]["membership"] == len(left)


def test_an_offline_episode_replays_identically_and_another_tree_diverges(tmp_path):
    log = tmp_path / "d.jsonl"
    run_episode("s3_member_leaves", "companion", 0, decisions=log, duration_s=20.0)
    assert replay(log) == {"identical": True, "decisions": len(read_decisions(log)) - 1}
    other = replay(log, tree="companion_fixed_cell")
    assert not other["identical"] and other["divergence"]["index"] >= 0


def test_recorded_answers_are_fed_back_at_their_recorded_times(tmp_path):
    log = tmp_path / "d.jsonl"
    run_episode("s3_member_leaves", "companion", 0, decisions=log, duration_s=16.0, config=VLM_LIKE,
                reasoner_filter=DropMember3())
    entries = read_decisions(log)
    outcomes = outcomes_from_log(entries[1:], "vlm")
    assert outcomes["group"] and all(o.delay_s == pytest.approx(1.0) for o in outcomes["group"] if o.ok)
    # without the recorded answers the re-run cannot know the 'VLM' dropped member 3 ...
    assert not replay(log)["identical"]
    # ... with them, every decision is the same
    assert replay(log, recorded_profiles=("vlm",))["identical"]


def test_the_replay_reasoner_runs_out_cleanly():
    from reasoning_helpers import group_scene

    r = ReplayReasoner({"group": [], "cell": []})
    answer = r.identify_group(group_scene(), None)
    assert not answer.ok and answer.error == "replay: no more recorded answers"


def test_cli_replay_and_bad_logs(tmp_path):
    log = tmp_path / "d.jsonl"
    run_episode("s1_baseline", "companion", 0, decisions=log, duration_s=5.0)
    out = subprocess.run([str(BIN / "bt-companion"), "replay", str(log), "--json"], capture_output=True, text=True)
    assert out.returncode == 0 and json.loads(out.stdout)["identical"] is True
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"t": 0, "kind": "ask"}\n')
    out = subprocess.run([str(BIN / "bt-companion"), "replay", str(bad)], capture_output=True, text=True)
    last = out.stderr.strip().splitlines()[-1]
    assert out.returncode == 2 and last.startswith("error: ") and "Traceback" not in out.stderr
    assert "not an episode's decision log" in last
