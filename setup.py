"""setuptools shim for colcon (ament_python); the metadata lives in pyproject.toml, once.

colcon calls ``setup.py`` directly, in one of two ways:

* ``colcon build``: ``setup.py install`` in the source folder. setuptools reads pyproject.toml
  itself; this file only adds what an ament package needs on top of a pip install: the ament
  index marker, package.xml, the params file and the launch file, and the trees, prompts and
  scenarios under ``share/bt_companion`` where ROS tools look for them.
* ``colcon build --symlink-install``: ``setup.py develop`` in colcon's build folder, into which
  colcon links only setup.py, setup.cfg, the top-level package ``bt_companion/`` and the data
  files. pyproject.toml is not there, so setuptools would guess the packages and stop
  ("Multiple top-level packages discovered in a flat-layout"); and legacy ``develop`` puts
  the build folder on the path as it is, which cannot map ``bt_companion.skills`` to
  ``skills/``. So there this file reads the metadata from the source's pyproject.toml and
  makes ``bt_companion/`` in the build folder a folder of links into the source: each of the
  package's own entries, plus one per ``package-dir`` mapping (``skills/`` as
  ``bt_companion/skills``). An edit in the source is live, as ``--symlink-install`` promises.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path
from typing import Any

from setuptools import setup

PACKAGE = "bt_companion"
HERE = Path(__file__).resolve().parent  # the source folder, also when colcon runs a link to this file


def _share(folder: str, pattern: str = "*.yaml") -> tuple[str, list[str]]:
    files = sorted(str(p.relative_to(HERE)) for p in (HERE / folder).glob(pattern))
    return (f"share/{PACKAGE}/{folder}", files)


DATA_FILES = [
    ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
    (f"share/{PACKAGE}", ["package.xml"]),
    _share("config"),
    _share("launch", "*.launch.py"),
    _share("trees"),
    _share("prompts"),
    _share("sim/scenarios"),
]


def _pyproject() -> dict[str, Any]:
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10
        import tomli as tomllib
    with open(HERE / "pyproject.toml", "rb") as f:
        return tomllib.load(f)


def _metadata(pyproject: dict[str, Any]) -> dict[str, Any]:
    """The setup() arguments that pyproject.toml's [project] and [tool.setuptools] say."""
    project, tool = pyproject["project"], pyproject.get("tool", {}).get("setuptools", {})
    entry_points = {group: [f"{k} = {v}" for k, v in eps.items()]
                    for group, eps in project.get("entry-points", {}).items()}
    entry_points["console_scripts"] = [f"{k} = {v}" for k, v in project.get("scripts", {}).items()]
    return {
        "name": project["name"],
        "version": project["version"],
        "description": project.get("description", ""),
        "install_requires": project.get("dependencies", []),
        "extras_require": project.get("optional-dependencies", {}),
        "entry_points": entry_points,
        "packages": tool["packages"],
        "package_data": tool.get("package-data", {}),
        "zip_safe": False,
    }


def _link_package(build: Path, package_dir: dict[str, str]) -> None:
    """Make ``build/bt_companion`` a folder of links to the source package and its mapped subpackages."""
    wanted = {entry.name: entry for entry in (HERE / PACKAGE).iterdir() if entry.name != "__pycache__"}
    for name, folder in package_dir.items():
        parts = name.split(".")
        if parts[0] != PACKAGE:
            raise SystemExit(f"setup.py: package-dir maps '{name}', outside {PACKAGE}")
        if len(parts) == 2:
            wanted[parts[1]] = HERE / folder
        else:  # a deeper package must lie inside its parent's folder, which the parent's link then brings
            parent = ".".join(parts[:-1])
            inside = Path(package_dir.get(parent, parent.replace(".", "/"))) / parts[-1]
            if Path(folder) != inside:
                raise SystemExit(f"setup.py: package-dir maps '{name}' to '{folder}', not '{inside}' "
                                 f"inside its parent's folder; a link layout cannot express that")
    target = build / PACKAGE
    if target.is_symlink():  # colcon's link to the source package: replaced by the layout
        target.unlink()
    target.mkdir(exist_ok=True)
    for entry in target.iterdir():
        want = wanted.get(entry.name)
        if entry.name == "__pycache__" or (want is not None and entry.is_symlink() and entry.resolve() == want):
            continue
        if entry.is_symlink() or not entry.is_dir():
            entry.unlink()
        else:
            shutil.rmtree(entry)
    for name, source in wanted.items():
        if not (target / name).is_symlink():
            (target / name).symlink_to(source)


def _setup_arguments() -> dict[str, Any]:
    if (Path.cwd() / "pyproject.toml").is_file():
        return {"data_files": DATA_FILES}  # setuptools reads pyproject.toml itself
    build = Path.cwd()
    linked = build / PACKAGE
    if not (linked.is_symlink() and linked.resolve() == HERE / PACKAGE) and not (linked.is_dir() and
                                                                                  not linked.is_symlink()):
        raise SystemExit(f"setup.py: run from the source folder {HERE} (pip install, colcon build), or from "
                         f"colcon's build folder under --symlink-install; {build} is neither")
    pyproject = _pyproject()
    _link_package(build, pyproject.get("tool", {}).get("setuptools", {}).get("package-dir", {}))
    return {**_metadata(pyproject), "data_files": DATA_FILES}


setup(**_setup_arguments())
