"""`colcon build`, with and without `--symlink-install`, gives what `ros2 run bt_companion companion` needs.

One build per mode (a module fixture, each in its own workspace under tmp), then: the install
tree (the executable, the ament index marker, package.xml, the params file and the launch
file, the trees, prompts and scenarios), where Python imports the package from after
sourcing ``install/setup.sh`` (the install tree; under --symlink-install, links into the
source), and the installed executable ticking the companion tree from its params file over
DDS for half a second. `--symlink-install` used to fail with "Multiple top-level packages
discovered in a flat-layout" (setup.py's answer is in its docstring).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
SOURCES = ["bt_companion", "skills", "sim", "trees", "prompts", "config", "launch", "resource", "package.xml",
           "setup.py", "setup.cfg", "pyproject.toml", "README.md"]
MODES = {"copy": [], "symlink": ["--symlink-install"]}


@dataclass(frozen=True)
class Workspace:
    mode: str
    src: Path  # the package's source folder in the workspace
    install: Path  # install/bt_companion
    root: Path

    def run(self, command: str, **kwargs) -> subprocess.CompletedProcess[str]:
        """``command`` in bash after sourcing the workspace's install/setup.sh, as a user would."""
        env = {**os.environ, "PYTHONNOUSERSITE": "1", **kwargs.pop("env", {})}
        cwd = kwargs.pop("cwd", self.root)
        return subprocess.run(["bash", "-c", f". {self.root / 'install' / 'setup.sh'} && {command}"], cwd=cwd,
                              env=env, capture_output=True, text=True, timeout=120, **kwargs)


def _build(root: Path, mode: str) -> Workspace:
    src = root / "src" / "bt_companion"
    src.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info")
    for name in SOURCES:
        path = REPO / name
        (shutil.copytree(path, src / name, ignore=ignore) if path.is_dir() else shutil.copy2(path, src / name))
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}"}
    result = subprocess.run([str(BIN / "colcon"), "build", "--base-paths", "src", *MODES[mode]], cwd=root, env=env,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, f"colcon build {' '.join(MODES[mode])}:\n" + result.stdout[-3000:] + \
        result.stderr[-3000:]
    return Workspace(mode, src, root / "install" / "bt_companion", root)


ROS_IMPORT = re.compile(r"^\s*(?:from|import)\s+(rclpy|rcl_interfaces|ament_index_python|launch_ros|launch|\w+_msgs)\b"
                        r"|import_module\(\"(rclpy|rcl_interfaces|\w+_msgs)\b", re.M)


def test_package_xml_declares_every_ros_package_the_code_imports():
    """rosdep installs what package.xml says: each ROS package imported anywhere must be there."""
    declared = {e.text for e in ET.parse(REPO / "package.xml").getroot() if e.tag in ("exec_depend", "depend")}
    imported = set()
    for path in [*REPO.glob("bt_companion/**/*.py"), *REPO.glob("sim/**/*.py"), *REPO.glob("skills/*.py"),
                 *REPO.glob("launch/*.py")]:
        imported |= {a or b for a, b in ROS_IMPORT.findall(path.read_text())}
    assert {"rclpy", "rcl_interfaces", "geometry_msgs", "launch_ros"} <= imported
    assert imported <= declared, f"imported, not in package.xml: {sorted(imported - declared)}"
    assert {"python3-numpy", "python3-scipy", "python3-yaml", "python3-opencv"} <= declared


@pytest.fixture(scope="module", params=list(MODES))
def ws(request, tmp_path_factory) -> Workspace:
    if shutil.which("colcon", path=str(BIN)) is None:
        pytest.fail("colcon is not installed in the venv (the dev extra installs colcon-core, colcon-ros)")
    return _build(tmp_path_factory.mktemp(f"ws_{request.param}"), request.param)


@pytest.mark.slow
def test_install_tree_has_the_executable_marker_params_and_launch_files(ws):
    install, share = ws.install, ws.install / "share" / "bt_companion"
    assert (install / "lib" / "bt_companion" / "companion").is_file()
    assert (install / "share" / "ament_index" / "resource_index" / "packages" / "bt_companion").is_file()
    for rel in ("package.xml", "config/companion.yaml", "launch/companion.launch.py"):
        installed = share / rel
        assert installed.is_file(), rel
        assert installed.read_text() == (REPO / rel).read_text(), rel
        if ws.mode == "symlink":  # a link into the source: an edit there is live
            assert installed.is_symlink() and installed.resolve() == (ws.src / rel).resolve(), rel
    for folder in ("trees", "prompts", "sim/scenarios"):
        shipped = {p.name for p in (REPO / folder).glob("*.yaml")}
        assert shipped and shipped == {p.name for p in (share / folder).glob("*.yaml")}, folder


@pytest.mark.slow
def test_python_imports_the_package_from_the_install(ws):
    where = ws.run(f"{sys.executable} -c 'import bt_companion.ros.companion_node as n, bt_companion.skills.stop as s, "
                   "bt_companion.sim.scenario as c, bt_companion.trees as t; "
                   "print(n.__file__); print(s.__file__); print(c.__file__); print(t.__file__)'", cwd="/")
    assert where.returncode == 0, where.stderr
    files = [Path(line) for line in where.stdout.split()]
    assert len(files) == 4
    if ws.mode == "copy":
        site = next(ws.install.glob("lib/python3*/site-packages"))
        for f in files:
            assert f.is_relative_to(site), f"imported from outside the install tree: {f}"
    else:
        build = ws.root / "build" / "bt_companion"
        expected = [ws.src / "bt_companion" / "ros" / "companion_node.py", ws.src / "skills" / "stop.py",
                    ws.src / "sim" / "scenario.py", ws.src / "trees" / "__init__.py"]
        for f, source in zip(files, expected, strict=True):
            # found in colcon's build folder, which links to the source (skills/ as bt_companion/skills)
            assert f.is_relative_to(build) and f.resolve() == source.resolve(), f


@pytest.mark.slow
def test_the_installed_executable_runs_the_companion_tree_from_its_params_file(ws):
    from test_ros_node import domain_id

    exe = ws.install / "lib" / "bt_companion" / "companion"
    help_out = ws.run(f"{exe} --help")
    assert help_out.returncode == 0 and "ros2 run bt_companion companion" in help_out.stdout, help_out.stderr
    params = ws.install / "share" / "bt_companion" / "config" / "companion.yaml"
    domain = domain_id(8 if ws.mode == "copy" else 9)
    out = ws.run(f"{exe} --duration-s 0.5 --ros-args --params-file {params} "
                 f"-p decisions:={ws.root / 'decisions.jsonl'}",
                 env={"ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
    assert out.returncode == 0 and "Traceback" not in out.stderr, out.stderr
    # the installed tree, found by name: in site-packages, or (symlink) in the build folder's links
    home = (next(ws.install.glob("lib/python3*/site-packages")) if ws.mode == "copy"
            else ws.root / "build" / "bt_companion")
    assert f"companion: tree 'Companion' from {home / 'bt_companion' / 'trees' / 'companion.yaml'}" in out.stderr, \
        out.stderr
