"""Inputs that fuzzing found crashing or hanging a parser (issue 10, part 4), pinned through the CLI.

Each must end in exit status 2 and exactly one ``error:`` line that names the file (and
line or field), never a traceback and never a hang.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from bt_companion.cli import main
from bt_companion.reasoning.parse import AnswerRejected, parse_group

TREE_HEAD = "format: bt_companion/1\nmain: M\ntrees:\n  M:\n    root:\n"
STOP = "      child: {type: Stop}\n"


def one_error(capsys, argv: list[str], *expect: str) -> str:
    rc = main(argv)
    err = capsys.readouterr().err
    lines = err.strip("\n").splitlines()
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    for pattern in expect:
        assert re.search(pattern, lines[0]), lines[0]
    return lines[0]


TREES = {
    "non_string_param": TREE_HEAD + "      type: Sequence\n      children:\n        - type: ReadSensors\n"
                        "          params: {5: 1}\n",
    "main_is_a_list": "format: bt_companion/1\nmain: [A]\ntrees:\n  A: {root: {type: Stop}}\n",
    "main_is_a_mapping": "format: bt_companion/1\nmain: {a: 1}\ntrees:\n  A: {root: {type: Stop}}\n",
    "int_tag_on_text": "format: !!int abc\ntrees: {}\n",
    "bool_tag_on_text": "format: !!bool maybe\ntrees: {}\n",
    "empty_int_tag": "format: !!int\ntrees: {}\n",
    "python_tag": "format: !!python/object:os.system x\ntrees: {}\n",
    "int_400_digits": TREE_HEAD + f"      type: Retry\n      num_failures: {'9' * 400}\n" + STOP,
    "float_400_digits": TREE_HEAD + f"      type: Timeout\n      duration: {'9' * 400}\n" + STOP,
    "int_5000_digits": TREE_HEAD + f"      type: Retry\n      num_failures: {'9' * 5000}\n" + STOP,
    "hex_20000_bits": TREE_HEAD + f"      type: Retry\n      num_failures: 0x{'f' * 5000}\n" + STOP,
    "nested_3000": "format: bt_companion/1\nmain: " + "[" * 3000 + "]" * 3000 + "\ntrees: {}\n",
    "nested_map_50000": "format: bt_companion/1\nmain: " + "{a: " * 50000 + "1" + "}" * 50000 + "\n",
    "nul_in_import": 'format: bt_companion/1\nimports: ["a\\0b.yaml"]\ntrees: {A: {root: {type: Stop}}}\n',
    "long_import_name": f"format: bt_companion/1\nimports: [{'a' * 5000}.yaml]\n"
                        "trees: {A: {root: {type: Stop}}}\n",
    "int_file_key": "format: bt_companion/1\n5: x\ntrees: {A: {root: {type: Stop}}}\n",
    "int_tree_key": "format: bt_companion/1\ntrees: {A: {root: {type: Stop}, 7: x}}\n",
    "control_character": "format: bt_companion/1\ndescription: \"\x07\"\ntrees: {A: {root: {type: Stop}}}\n",
    "bad_timestamp": "format: !!timestamp 2020-13-45 x\ntrees: {}\n",
    "too_many_nodes": TREE_HEAD + "      type: Sequence\n      children:\n" + "        - {type: Stop}\n" * 300,
    "alias_of_a_list": "format: bt_companion/1\nimports: &a [x.yaml]\ndescription: *a\ntrees: {}\n",
}


@pytest.mark.parametrize("name", list(TREES))
def test_tree_validate_refuses_in_one_line(name, tmp_path, capsys):
    path = tmp_path / "t.yaml"
    path.write_text(TREES[name], encoding="utf-8")
    one_error(capsys, ["tree", "validate", str(path)], r"t\.yaml(:\d+)?[: ]")


def test_tree_over_the_size_budget(tmp_path, capsys):
    path = tmp_path / "t.yaml"
    path.write_text("format: bt_companion/1\n" + "# padding\n" * 20_000, encoding="utf-8")
    one_error(capsys, ["tree", "validate", str(path)], r"t\.yaml: over the 100000 byte limit")


def test_tree_not_utf8(tmp_path, capsys):
    path = tmp_path / "t.yaml"
    path.write_bytes(b"format: bt_companion/1\ndescription: \xff\xfe\n")
    one_error(capsys, ["tree", "validate", str(path)], r"t\.yaml:2: not UTF-8")


SCENARIO = """\
format: bt_companion.scenario/1
name: fuzz
duration_s: 20
world: {bounds_m: {x: [-5, 25], y: [-5, 5]}}
robot: {start: [0.0, -1.2, 0.0]}
people:
  - {id: 1, start: [1.0, 0.0], speed_mps: 1.1, path: [[15, 0]], group: companion}
  - {id: 2, start: [1.0, 0.8], speed_mps: 1.1, path: [{to: [15, 0.8], speed_mps: 1.2}], group: companion}
"""


@pytest.mark.parametrize(
    ("old", "new", "expect"),
    [
        ("duration_s: 20", "duration_s: !!bool maybe", r":3: YAML error"),
        ("duration_s: 20", "duration_s: !!int", r":3: YAML error"),
        ("duration_s: 20", f"duration_s: {'9' * 400}", r":3: YAML error: integer .* out of range"),
        ("duration_s: 20", "duration_s: 1.0e+300", r":3: duration_s: .* out of range"),
        ("x: [-5, 25]", "x: [-1.0e+308, 1.0e+308]", r":4: world\.bounds_m\.x\[0\]: .* out of range"),
        ("x: [-5, 25]", "x: [-900, 900]", r":4: world\.bounds_m\.x: .* at most 500 m long"),
        ("path: [[15, 0]]", "path: [[15, 0, " + "[" * 3000 + "]" * 3000 + "]]", r"nested deeper than 100"),
        ("group: companion}\n  - {id: 2", "group: !custom v}\n  - {id: 2", r":7: YAML error: .*!custom"),
        ("{id: 1,", "{? [a]: 1, id: 1,", r":7: people\[0\]: keys must be strings"),
    ],
)
def test_scenario_crashes_refused_in_one_line(old, new, expect, tmp_path, capsys):
    assert old in SCENARIO
    path = tmp_path / "sc.yaml"
    path.write_text(SCENARIO.replace(old, new), encoding="utf-8")
    # Only loading: the tree does not exist, so an accepted scenario would end at the tree's error.
    one_error(capsys, ["sim", "--scenario", str(path), "--tree", str(tmp_path / "none.yaml")], r"sc\.yaml", expect)


def test_scenario_not_utf8(tmp_path, capsys):
    path = tmp_path / "sc.yaml"
    path.write_bytes(SCENARIO.encode().replace(b"name: fuzz", b"name: fu\xffzz"))
    one_error(capsys, ["sim", "--scenario", str(path), "--tree", "none.yaml"], r"sc\.yaml:2: not UTF-8")


RUN_CONFIG_CASES = [
    ("{backend: geometric, seed: -1}", r"config reasoners\.p: seed must be an integer in 0\.\.2\*\*63-1, got -1"),
    ("{backend: geometric, seed: 1.5}", r"seed must be an integer"),
    ("{backend: openai, model: m, temperature: .nan}",
     r"reasoners\.p: temperature must be a number in 0\.\.2, got nan"),
    ("{backend: openai, model: m, temperature: 1e308}", r"temperature must be a number in 0\.\.2"),
    (f"{{backend: openai, model: m, max_tokens: {'9' * 400}}}", r"integer .* out of range"),
    ("{backend: openai, model: m, max_tokens: 0x7fffffffffffffff}", r"max_tokens must be an integer in 1\.\.1e\+06"),
    ("{backend: openai, model: m, timeout_s: 1e308}", r"timeout_s must be .*<= 120"),
    ("{backend: openai, model: m, base_url: 'http://x:.NaN/v1'}", r"reasoners\.p: openai backend: base_url must be"),
    ("{backend: openai, model: m, base_url: 'ftp://x/v1'}", r"base_url must be an http"),
    ("{backend: openai, model: m, api_key_env: 'sk-abc def'}", r"api_key_env must be the name"),
    ("{backend: gemini, model: m, api_key_env: 'é☃'}", r"reasoners\.p: gemini backend: api_key_env must be the name"),
    ("{backend: geometric, latency: {dist: [x]}}", r"latency needs fixed_s, paper, or dist"),
    ("{backend: geometric, latency: {paper: [x]}}", r"latency paper model must be one of"),
    ("{backend: geometric, latency: 1.0e+308}", r"latency seconds must be a number of seconds in 0\.\.3600"),
    ("{backend: geometric, latency: {dist: lognormal, mean_s: 1.0e-300, std_s: 1}}", r"std_s <= 100 \* mean_s"),
    ("{backend: geometric, deadline_s: 1e308}", r"deadline_s must be a number of seconds"),
    (f"{{backend: geometric, period_s: {'9' * 400}}}", r"integer .* out of range"),
]


@pytest.mark.parametrize(("profile", "expect"), RUN_CONFIG_CASES)
def test_reasoner_profile_nonsense_refused(profile, expect, tmp_path, capsys):
    from bt_companion.clock import ManualClock
    from bt_companion.config import load_run_config
    from bt_companion.errors import UserError
    from bt_companion.reasoning.profiles import resolve_profile
    from bt_companion.reasoning.service import ReasonerService

    path = tmp_path / "run.yaml"
    path.write_text(f"reasoners:\n  p: {profile}\n", encoding="utf-8")
    with pytest.raises(UserError) as info:
        config = load_run_config(path)
        ReasonerService(resolve_profile(config, "p"), ManualClock())
    message = str(info.value)
    assert "\n" not in message and re.search(expect, message), message
    assert "sk-abc" not in message  # a key pasted as api_key_env is never shown


def test_eval_groups_frame_jump_to_2_31_is_fast(tmp_path, capsys):
    """Three lines whose frames jump to 2^31 - 1 used to loop over every window in between."""
    obs = tmp_path / "obsmat.txt"
    obs.write_text("0 1 1 0 1 0 0 0\n1 1 1 0 1 0 0 0\n2147483647 2 1 0 1 0 0 0\n")
    groups = tmp_path / "groups.txt"
    groups.write_text("1 2\n")
    assert main(["eval-groups", "--obsmat", str(obs), "--groups", str(groups), "--json"]) == 0
    assert '"windows": 3' in capsys.readouterr().out


@pytest.mark.parametrize("which", ["obsmat", "groups"])
def test_eval_groups_not_utf8(which, tmp_path, capsys):
    obs = tmp_path / "obsmat.txt"
    obs.write_text("0 1 1 0 1 0 0 0\n10 1 1 0 1 0 0 0\n0 2 1 0 2 0 0 0\n")
    groups = tmp_path / "groups.txt"
    groups.write_text("1 2\n")
    bad = obs if which == "obsmat" else groups
    bad.write_bytes(bad.read_bytes() + b"\xff\xfe 3\n")
    line = 4 if which == "obsmat" else 2
    one_error(capsys, ["eval-groups", "--obsmat", str(obs), "--groups", str(groups)],
              rf"{which}\.txt:{line}: not UTF-8")


@pytest.mark.parametrize(
    "text",
    [
        '{"reasoning": "r", "members": [1], "members": [2]}',
        '```json\n{"reasoning": "r", "reasoning": "s", "members": [1]}\n```',
        '{"reasoning": "r", "members": [1, {"a": 1, "a": 2}]}',
    ],
)
def test_duplicate_json_keys_are_a_rejection(text):
    with pytest.raises(AnswerRejected) as info:
        parse_group(text, live_ids={1, 2}, t=0.0)
    assert info.value.reason == "duplicate_key"


def test_fuzz_harness_reproducer_paths_exist():
    """The long run's seeds include the ETH files when the workplace has them (tests skip otherwise)."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
    import fuzz_parsers

    assert len(fuzz_parsers.eth_seeds()) >= 1
