"""setuptools shim for colcon (ament_python); the metadata lives in pyproject.toml.

colcon calls ``setup.py`` directly, so this file only adds what an ament package needs
on top of the pip install: the ament index marker, package.xml, and the trees, prompts
and scenarios under ``share/bt_companion`` where ROS tools look for them.
"""

from pathlib import Path

from setuptools import setup

PACKAGE = "bt_companion"
HERE = Path(__file__).parent


def _share(folder: str, pattern: str = "*.yaml") -> tuple[str, list[str]]:
    files = sorted(str(p.relative_to(HERE)) for p in (HERE / folder).glob(pattern))
    return (f"share/{PACKAGE}/{folder}", files)


setup(
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        _share("trees"),
        _share("prompts"),
        _share("sim/scenarios"),
    ],
)
