"""The CLI: one clear line and exit 2 on bad input, never a traceback; show, dot, skills, schema."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from bt_companion.cli import main

BIN = Path(sys.executable).parent

GOOD = """
format: bt_companion/1
main: Main
trees:
  Main:
    root:
      type: Selector
      children:
        - {type: FreshData, params: {max_age_s: 0.5}, in: {value: "{frame}"}}
        - {type: Stop, params: {reason: no data}}
"""


def test_validate_ok_and_error(write_yaml, capsys):
    good = write_yaml("good.yaml", GOOD)
    assert main(["tree", "validate", str(good)]) == 0
    assert capsys.readouterr().out.startswith(f"OK {good}: tree 'Main', 3 nodes, 2 skills")
    bad = write_yaml("bad.yaml", GOOD.replace("max_age_s", "max_age"))
    assert main(["tree", "validate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err == ("error: bad.yaml:8 Main/Selector[0]/FreshData: unknown parameter 'max_age' "
                   "(did you mean 'max_age_s'?)\n")


def test_missing_file_is_one_line(capsys):
    assert main(["tree", "validate", "/nonexistent/tree.yaml"]) == 2
    assert capsys.readouterr().err == "error: no tree file '/nonexistent/tree.yaml'\n"


def test_show_prints_tree_and_wiring(write_yaml, capsys):
    assert main(["tree", "show", str(write_yaml("good.yaml", GOOD))]) == 0
    out = capsys.readouterr().out
    assert "Selector" in out and "FreshData" in out and "Stop" in out
    assert "Main/Selector[0]/FreshData.value <- /frame" in out


def test_dot_writes_a_graph(write_yaml, tmp_path, capsys):
    target = tmp_path / "tree.dot"
    assert main(["tree", "dot", str(write_yaml("good.yaml", GOOD)), "-o", str(target)]) == 0
    text = target.read_text()
    assert text.startswith("digraph") and "FreshData" in text


def test_skills_json_and_schema(capsys):
    assert main(["skills", "--json"]) == 0
    skills = {s["id"]: s for s in json.loads(capsys.readouterr().out)}
    assert {"Stop", "FreshData", "WaitForFreshData", "BlackboardCondition", "ReadSensors"} <= set(skills)
    assert skills["FreshData"]["parameters"]["max_age_s"]["required"] is True
    assert skills["ReadSensors"]["outputs"]["frame"]["type"] == "SensorFrame"
    assert main(["skills", "--schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    variants = {v["properties"]["type"]["const"] for v in schema["$defs"]["node"]["oneOf"]}
    assert {"Sequence", "Selector", "Timeout", "SubTree", "Stop"} <= variants


@pytest.mark.slow
def test_console_script_version_and_no_traceback_on_yaml_error(write_yaml):
    out = subprocess.run([str(BIN / "bt-companion"), "--version"], capture_output=True, text=True, check=True)
    assert out.stdout.strip().startswith("bt-companion ")
    bad = write_yaml("broken.yaml", "format: bt_companion/1\ntrees: [\n")
    res = subprocess.run([str(BIN / "bt-companion"), "tree", "validate", str(bad)], capture_output=True, text=True)
    assert res.returncode == 2
    assert "Traceback" not in res.stderr and res.stderr.startswith("error: ")
    assert "broken.yaml:" in res.stderr


@pytest.mark.parametrize("tree_file", sorted((Path(__file__).parents[1] / "trees").glob("*.yaml")))
def test_every_shipped_tree_validates(tree_file, capsys):
    assert main(["tree", "validate", str(tree_file)]) == 0, capsys.readouterr().err


def test_dot_into_missing_folder_is_one_line(write_yaml, capsys):
    assert main(["tree", "dot", str(write_yaml("good.yaml", GOOD)), "-o", "/nonexistent/dir/t.dot"]) == 2
    err = capsys.readouterr().err
    assert err == "error: cannot write /nonexistent/dir/t.dot: folder /nonexistent/dir does not exist\n"
