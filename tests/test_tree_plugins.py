"""Skills from other installed packages appear through entry points; duplicate ids are refused."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from plugin_helpers import make_plugin_package, pip_install_into

from bt_companion.tree.registry import RegistryError, SkillRegistry

pytestmark = pytest.mark.slow

BIN = Path(sys.executable).parent


HELLO = textwrap.dedent('''
        from py_trees.common import Status
        from bt_companion.tree.skill import Param, Skill

        class Hello(Skill):
            """Say hello from a third-party package."""
            INPUT_PORTS = {}
            OUTPUT_PORTS = {}
            PARAMETERS = {"greeting": Param(str, default="hi", description="what to say")}

            def update(self):
                self.feedback_message = self.params.greeting
                return Status.SUCCESS
    ''')


def _make_plugin(root: Path, dist: str, module: str, skill_id: str) -> Path:
    return make_plugin_package(root, dist, module, HELLO, "bt_companion.skills", skill_id, "Hello")


@pytest.fixture(scope="module")
def plugin_site(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("plugins")
    site = root / "site"
    pip_install_into(_make_plugin(root, "bt-hello-plugin", "bt_hello", "Hello"), site)
    return site


def test_plugin_from_separately_installed_package_is_listed_and_loads(plugin_site, write_yaml):
    env = {**os.environ, "PYTHONPATH": str(plugin_site)}
    listed = subprocess.run([str(BIN / "bt-companion"), "skills", "--json"], env=env,
                            capture_output=True, text=True, check=True)
    skills = {s["id"]: s for s in json.loads(listed.stdout)}
    assert skills["Hello"]["package"] == "bt-hello-plugin"
    assert skills["Hello"]["parameters"]["greeting"]["default"] == "hi"
    tree = write_yaml("hello.yaml", """
        format: bt_companion/1
        main: Main
        trees:
          Main:
            root: {type: Hello, params: {greeting: hello}}
    """)
    checked = subprocess.run([str(BIN / "bt-companion"), "tree", "validate", str(tree)], env=env,
                             capture_output=True, text=True)
    assert checked.returncode == 0, checked.stderr
    assert checked.stdout.startswith("OK ")


def test_two_providers_of_one_id_is_an_error_naming_both(tmp_path, monkeypatch):
    site = tmp_path / "site"
    pip_install_into(_make_plugin(tmp_path, "bt-stop-clash", "bt_stop_clash", "Stop"), site)
    monkeypatch.syspath_prepend(str(site))
    with pytest.raises(RegistryError) as info:
        SkillRegistry.from_entry_points()
    message = str(info.value)
    assert "skill id 'Stop' is provided twice" in message
    assert "bt_companion.skills.stop:Stop" in message and "(package bt_companion)" in message
    assert "bt_stop_clash:Hello" in message and "(package bt-stop-clash)" in message


def test_cli_reports_duplicate_in_one_line(tmp_path):
    site = tmp_path / "site"
    pip_install_into(_make_plugin(tmp_path, "bt-stop-clash2", "bt_stop_clash2", "Stop"), site)
    env = {**os.environ, "PYTHONPATH": str(site)}
    out = subprocess.run([str(BIN / "bt-companion"), "skills"], env=env, capture_output=True, text=True)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and out.stderr.startswith("error: skill id 'Stop' is provided twice")
