"""The README's YAML examples are real: the tree loads, the scenario loads, the profiles resolve."""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from bt_companion.reasoning.profiles import resolve_profile

README = Path(__file__).resolve().parents[1] / "README.md"


def _yaml_blocks() -> list[str]:
    return re.findall(r"```yaml\n(.*?)```", README.read_text(encoding="utf-8"), flags=re.S)


def test_reasoner_profiles_in_readme_resolve():
    blocks = [b for b in _yaml_blocks() if b.startswith("reasoners:")]
    assert blocks, "README lost its reasoners example"
    config = yaml.safe_load(blocks[0])
    backends = {name: resolve_profile(config, name).backend for name in config["reasoners"]}
    assert backends == {"vlm": "openai", "local": "openai", "gemini": "gemini", "onboard": "transformers",
                        "offline": "geometric"}


def test_scenario_example_in_readme_loads(tmp_path):
    from bt_companion.sim.scenario import load_scenario

    block = next(b for b in _yaml_blocks() if b.startswith("format: bt_companion.scenario/1"))
    path = tmp_path / "example.yaml"
    path.write_text(block, encoding="utf-8")
    scenario = load_scenario(path)
    assert scenario.name == "s3_member_leaves"


def test_tree_example_in_readme_loads(tmp_path):
    from bt_companion.tree import load_tree

    block = next(b for b in _yaml_blocks() if b.startswith("format: bt_companion/1"))
    path = tmp_path / "example.yaml"
    path.write_text(block, encoding="utf-8")
    tree = load_tree(path)
    assert tree.name == "Companion"
    assert {type(s).__name__ for s in tree.skills} == {"ReadSensors", "FreshData", "DetectPeople", "FollowNearest",
                                                       "Stop"}
