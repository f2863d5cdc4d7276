"""An episode is a function of its arguments, not of what ran before it in the process.

``bench --workers 1`` runs episodes one after another in one process, ``--workers N`` each in a
fresh process (``sim.bench.run_parallel``), and ``replay`` re-runs one from its log: all three
rely on an episode giving the same result wherever it runs. Compared: the whole result dict and
the decision log, less what measures this computer (tick times, real-time factor, the
reasoner's compute time, overruns) and the paths of the files written.
"""

from __future__ import annotations

import json
import math
import random
from pathlib import Path

import numpy as np
import pytest
import torch
from py_trees.common import Status
from py_trees.ports import PortInformation
from sim_test_skills import sim_registry

from bt_companion.model import VelocityCommand
from bt_companion.sim.bench import run_parallel
from bt_companion.sim.runner import run_episode
from bt_companion.sim.scenario import parse_scenario
from bt_companion.tree.registry import SkillRegistry
from bt_companion.tree.skill import Param, Skill

pytestmark = pytest.mark.slow

#: Result keys that measure the computer, not the episode, or name where files went.
TIMING_KEYS = {"tick_ms_p50", "tick_ms_p95", "real_time_factor", "reasoner_latency_s", "tick_overruns",
               "decisions", "record_dir"}


def comparable(result: dict) -> dict:
    return {k: v for k, v in result.items() if k not in TIMING_KEYS}


def decisions(path: Path) -> list[dict]:
    """The decision log less the measured latencies (as ``replay`` compares it)."""
    out = []
    for line in path.read_text().splitlines():
        entry = json.loads(line)
        entry.pop("latency_s", None)
        out.append(entry)
    return out


def test_an_episode_gives_the_same_result_after_others_and_in_a_fresh_process(tmp_path: Path) -> None:
    # s4: a newcomer joins at t = 12 s, so tracks, the group, the cells and MPPI all have a history
    job = {"scenario": "s4_member_joins", "tree": "trees/companion.yaml", "seed": 1, "perception": "lidar",
           "duration_s": 15.0}
    run_episode("s1_baseline", "trees/companion.yaml", seed=0, perception="lidar", duration_s=8.0)
    after_other = run_episode(**job, decisions=tmp_path / "after_other.jsonl")
    again = run_episode(**job, decisions=tmp_path / "again.jsonl")
    (fresh,) = run_parallel([{**job, "decisions": str(tmp_path / "fresh.jsonl")}], workers=1)

    assert after_other["ticks"] == 150 and after_other["robot_distance_m"] > 5.0  # it did something
    assert comparable(after_other) == comparable(fresh)
    assert comparable(again) == comparable(fresh)
    expected = decisions(tmp_path / "fresh.jsonl")
    assert decisions(tmp_path / "after_other.jsonl") == expected
    assert decisions(tmp_path / "again.jsonl") == expected


class NoisyDrive(Skill):
    """Drives forward at a speed drawn each tick from the process-global generators, and changes
    torch's thread count without putting it back (a plugin's habits)."""

    INPUT_PORTS: dict[str, PortInformation] = {}
    OUTPUT_PORTS: dict[str, PortInformation] = {}
    PARAMETERS = {"until_s": Param(float, default=math.inf, description="stop at this sim time")}

    def on_setup(self, context) -> None:
        self._io = context.io
        torch.set_num_threads(1 if torch.get_num_threads() > 1 else 2)

    def update(self) -> Status:
        if self.clock.now() >= self.params.until_s:
            return Status.FAILURE
        speed = 0.2 * np.random.random() + 0.2 * random.random() + 0.2 * float(torch.rand(1))
        self._io.command(VelocityCommand(speed, 0.0, 0.0))
        return Status.RUNNING


def noisy_setup(write_yaml):
    registry = sim_registry()
    registry.extend(SkillRegistry.from_classes({"NoisyDrive": NoisyDrive}))
    scenario = parse_scenario("""\
format: bt_companion.scenario/1
name: noisy
duration_s: 3
world: {bounds_m: {x: [-5, 40], y: [-6, 6]}}
robot: {start: [0.0, -1.0, 0.0]}
people:
  - {id: 1, start: [2.0, 1.0], speed_mps: 0.5, path: [[30, 1.0]], group: companion}
""", "noisy.yaml")
    tree = write_yaml("noisy.yaml", "format: bt_companion/1\nmain: T\ntrees:\n  T:\n    root:\n"
                                    "      {type: NoisyDrive}\n")
    return scenario, tree, registry


def test_the_global_generators_are_the_episodes_own_and_the_callers_come_back(write_yaml) -> None:
    scenario, tree, registry = noisy_setup(write_yaml)

    def episode(seed: int) -> float:
        r = run_episode(scenario, tree, seed=seed, perception="oracle", registry=registry, gate=False)
        assert r["ticks"] == 30
        return float(r["robot_distance_m"])

    np.random.seed(1)
    random.seed(1)
    torch.manual_seed(1)
    first = episode(3)
    caller_draws = (np.random.random(), random.random(), float(torch.rand(1)))
    np.random.seed(1)
    random.seed(1)
    torch.manual_seed(1)
    assert caller_draws == (np.random.random(), random.random(), float(torch.rand(1)))  # as if no episode ran

    np.random.seed(99)  # another state in the caller: the episode does not see it
    random.seed(99)
    torch.manual_seed(99)
    threads = torch.get_num_threads()
    assert episode(3) == first
    assert torch.get_num_threads() == threads  # the skill's change did not outlive its episode
    assert episode(4) != first  # the draws do follow the episode's seed
