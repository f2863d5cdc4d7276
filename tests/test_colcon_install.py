"""`colcon build` of the repo gives what `ros2 run bt_companion companion` needs, and it runs."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
SOURCES = ["bt_companion", "skills", "sim", "trees", "prompts", "resource", "package.xml", "setup.py",
           "setup.cfg", "pyproject.toml", "README.md"]


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory) -> Path:
    if shutil.which("colcon", path=str(BIN)) is None:
        pytest.fail("colcon is not installed in the venv (the dev extra installs colcon-core, colcon-ros)")
    ws = tmp_path_factory.mktemp("ws")
    src = ws / "src" / "bt_companion"
    src.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info")
    for name in SOURCES:
        path = REPO / name
        (shutil.copytree(path, src / name, ignore=ignore) if path.is_dir() else shutil.copy2(path, src / name))
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}"}
    result = subprocess.run([str(BIN / "colcon"), "build", "--base-paths", "src"], cwd=ws, env=env,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return ws / "install" / "bt_companion"


def test_install_tree_has_executable_and_ament_marker(colcon_install):
    assert (colcon_install / "lib" / "bt_companion" / "companion").is_file()
    assert (colcon_install / "share" / "ament_index" / "resource_index" / "packages" / "bt_companion").is_file()
    assert (colcon_install / "share" / "bt_companion" / "package.xml").is_file()
    share = colcon_install / "share" / "bt_companion"
    for folder in ("trees", "prompts", "sim/scenarios"):
        shipped = {p.name for p in (REPO / folder).glob("*.yaml")}
        assert shipped and shipped == {p.name for p in (share / folder).glob("*.yaml")}, folder


def test_companion_runs_help_from_the_install_tree(colcon_install):
    site = next(colcon_install.glob("lib/python3*/site-packages"))
    env = {**os.environ, "PYTHONPATH": str(site), "PYTHONNOUSERSITE": "1"}
    out = subprocess.run([str(colcon_install / "lib" / "bt_companion" / "companion"), "--help"], env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "ros2 run bt_companion companion" in out.stdout
    where = subprocess.run([sys.executable, "-c", "import bt_companion.sim, bt_companion.skills, bt_companion.trees;"
                            "print(bt_companion.sim.__file__); print(bt_companion.trees.__file__)"],
                           env=env, capture_output=True, text=True, check=True, cwd=colcon_install)
    for line in where.stdout.split():
        assert line.startswith(str(site)), f"imported from outside the install tree: {line}"
