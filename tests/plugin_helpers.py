"""Write a tiny third-party package and pip-install it into a folder, as a user's plugin would be."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path


def make_plugin_package(root: Path, dist: str, module: str, code: str, group: str, name: str, target: str) -> Path:
    """A package ``dist`` whose module ``module`` holds ``code`` and declares ``name = module:target`` in ``group``."""
    pkg = root / dist
    (pkg / module).mkdir(parents=True)
    (pkg / module / "__init__.py").write_text(code)
    (pkg / "pyproject.toml").write_text(textwrap.dedent(f'''
        [build-system]
        requires = ["setuptools>=68"]
        build-backend = "setuptools.build_meta"
        [project]
        name = "{dist}"
        version = "0.0.1"
        [project.entry-points."{group}"]
        {name} = "{module}:{target}"
        [tool.setuptools]
        packages = ["{module}"]
    '''))
    return pkg


def pip_install_into(pkg: Path, site: Path) -> None:
    """``pip install --target site`` offline and without build isolation (nothing is downloaded)."""
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                    "--no-index", "--target", str(site), str(pkg)], check=True, capture_output=True)
