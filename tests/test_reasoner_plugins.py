"""Reasoner backends from other installed packages appear through entry points; duplicate names are refused."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import pytest
from plugin_helpers import make_plugin_package, pip_install_into

from bt_companion.errors import ConfigError
from bt_companion.reasoning.backends import BackendError, BackendRegistry, ReasonerBackend
from bt_companion.settings import setting

BIN = Path(sys.executable).parent

ECHO = '''
from dataclasses import dataclass

from bt_companion.model import Group
from bt_companion.reasoning.backends import REQUIRED, ReasonerBackend
from bt_companion.reasoning.base import CellAnswer, GroupAnswer
from bt_companion.settings import setting


@dataclass(frozen=True)
class EchoOptions:
    reply: str = setting(REQUIRED, "the reasoning every answer carries")
    row: int = setting(1, "the row of every cell answer", minimum=1)
    col: int = setting(1, "the column of every cell answer", minimum=1)


class EchoReasoner:
    def __init__(self, name, options):
        self.name = name
        self.options = options

    def identify_group(self, scene, previous):
        return GroupAnswer(Group(frozenset(scene.track_ids), scene.t), self.options.reply, 0.0, self.name, scene.t)

    def select_cell(self, scene, group, space, previous):
        o = self.options
        return CellAnswer(space.cell(o.row, o.col), o.reply, 0.0, self.name, scene.t)


class EchoBackend(ReasonerBackend):
    """Answers with everyone tracked and one fixed cell."""

    Options = EchoOptions

    def default_deadline_s(self, options):
        return 0.25 + options.row

    def build(self, options, profile):
        return EchoReasoner(f"echo:{profile.name}", options)
'''


def _make_plugin(root: Path, dist: str, module: str, backend_name: str) -> Path:
    return make_plugin_package(root, dist, module, ECHO, "bt_companion.reasoners", backend_name, "EchoBackend")


@pytest.fixture(scope="module")
def plugin_site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("reasoner_plugins")
    site = root / "site"
    pip_install_into(_make_plugin(root, "bt-echo-reasoner", "bt_echo_reasoner", "echo"), site)
    return site


# Runs in a subprocess with the plugin's site on PYTHONPATH: the profile machinery and the
# service find the backend by its entry point, with nothing in bt_companion naming it.
SCRIPT = '''
import json, sys, time
import numpy as np
from bt_companion.clock import ManualClock
from bt_companion.errors import ConfigError
from bt_companion.model import Cell, RobotState, Scene, Track
from bt_companion.reasoning.profiles import build_reasoner, resolve_profile
from bt_companion.reasoning.service import ReasonerService

def track(i, x, y):
    hist = np.array([[9.0, x - 1.0, y], [10.0, x, y]])
    return Track(id=i, t=10.0, x=x, y=y, vx=1.0, vy=0.0, history=hist)

class Grid:
    n_rows = n_cols = 5
    def cell(self, row, col):
        return Cell(row, col, float(col), float(row))
    def is_safe(self, row, col):
        return True

scene = Scene(t=10.0, robot=RobotState(t=10.0, x=0.0, y=-1.0, yaw=0.0, vx=1.0),
              tracks=(track(1, 0.0, 0.0), track(2, 0.5, 0.5)))
config = {"reasoners": {"e": {"backend": "echo", "reply": "hello", "row": 2, "col": 3, "max_age_s": 3}}}
out = {}
profile = resolve_profile(config, "e")
out["profile"] = [profile.backend, profile.options, profile.deadline_s, profile.period_s, profile.max_age_s,
                  profile.inline]
reasoner = build_reasoner(profile)
cell = reasoner.select_cell(scene, None, Grid(), None)
out["cell"] = [cell.cell.row, cell.cell.col, cell.reasoning, cell.backend]

service = ReasonerService(profile, ManualClock(10.0))
channel = service.channels["group"]
channel.submit(scene, None)
deadline = time.monotonic() + 5.0
while channel.latest is None:
    assert time.monotonic() < deadline, channel.last_error
    time.sleep(0.01)
    channel.poll()
answer = channel.latest.answer
out["group"] = [sorted(answer.group.members), answer.reasoning, answer.backend]
out["service"] = [service.label, service.fallback_is_distinct, type(service.fallback).__name__]
service.close()

errors = {}
bad = {
    "typo": {"backend": "echo", "reply": "x", "rwo": 2},
    "missing": {"backend": "echo"},
    "range": {"backend": "echo", "reply": "x", "row": 0},
    "type": {"backend": "echo", "reply": "sk-not-a-key-but-secret-looking", "col": "sk-secret-value"},
    "backend": {"backend": "ecoh", "reply": "x"},
}
for key, prof in bad.items():
    try:
        resolve_profile({"reasoners": {key: prof}}, key)
        errors[key] = None
    except ConfigError as exc:
        errors[key] = str(exc)
out["errors"] = errors
out["sdks"] = sorted(m for m in sys.modules if m.split(".")[0] in ("openai", "google", "transformers"))
print(json.dumps(out))
'''


@pytest.mark.slow
def test_backend_from_separately_installed_package_resolves_answers_and_checks_options(
    plugin_site: Path, tmp_path: Path
) -> None:
    env = {**os.environ, "PYTHONPATH": str(plugin_site)}
    script = tmp_path / "use_echo.py"
    script.write_text(SCRIPT)
    ran = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=120)
    assert ran.returncode == 0, ran.stderr
    out = json.loads(ran.stdout.strip().splitlines()[-1])
    # The backend's own declaration sets the options, its deadline and the worker's mode.
    assert out["profile"] == ["echo", {"reply": "hello", "row": 2, "col": 3}, 2.25, 1.0, 3.0, False]
    assert out["cell"] == [2, 3, "hello", "echo:e"]
    assert out["group"] == [[1, 2], "hello", "echo:e"]
    assert out["service"] == ["e:echo", True, "GeometricReasoner"]
    errors = out["errors"]
    assert errors["typo"].startswith("config reasoners.typo: unknown keys ['rwo'] for backend echo")
    assert "(did you mean 'row'?)" in errors["typo"]
    assert errors["missing"] == (
        "config reasoners.missing: backend echo needs 'reply' (the reasoning every answer carries)"
    )
    assert errors["range"] == "config reasoners.range: row must be an integer >= 1, got 0"
    assert errors["type"] == "config reasoners.type: col must be an integer >= 1, got a str"
    assert "sk-" not in errors["type"]  # option values never reach a message
    assert "backend must be one of" in errors["backend"] and "'echo'" in errors["backend"]
    assert "(did you mean 'echo'?)" in errors["backend"]
    assert out["sdks"] == []  # finding backends imports no VLM SDK


@pytest.mark.slow
def test_cli_lists_plugin_backend_with_its_options(plugin_site: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(plugin_site)}
    listed = subprocess.run([str(BIN / "bt-companion"), "reasoners", "--json"], env=env,
                            capture_output=True, text=True, check=True)
    backends = {b["name"]: b for b in json.loads(listed.stdout)}
    assert {"geometric", "openai", "gemini", "transformers", "echo"} <= set(backends)
    echo = backends["echo"]
    assert echo["package"] == "bt-echo-reasoner" and echo["summary"].startswith("Answers with everyone")
    assert echo["options"]["reply"] == {"type": "str", "description": "the reasoning every answer carries",
                                        "required": True}
    assert echo["options"]["row"]["default"] == 1 and echo["options"]["row"]["minimum"] == 1
    assert backends["geometric"]["inline"] is True
    assert backends["openai"]["options"]["model"]["required"] is True


@pytest.mark.slow
def test_two_providers_of_one_backend_name_is_an_error_naming_both(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    site = tmp_path / "site"
    pip_install_into(_make_plugin(tmp_path, "bt-geometric-clash", "bt_geometric_clash", "geometric"), site)
    monkeypatch.syspath_prepend(str(site))
    with pytest.raises(BackendError) as info:
        BackendRegistry.from_entry_points()
    message = str(info.value)
    assert "reasoner backend 'geometric' is provided twice" in message
    assert "bt_companion.reasoning.geometric:GeometricReasonerBackend" in message
    assert "(package bt_companion)" in message
    assert "bt_geometric_clash:EchoBackend" in message and "(package bt-geometric-clash)" in message
    assert isinstance(info.value, ConfigError)  # reported in one line like any config error


@pytest.mark.slow
def test_cli_reports_duplicate_backend_in_one_line(tmp_path: Path) -> None:
    site = tmp_path / "site"
    pip_install_into(_make_plugin(tmp_path, "bt-openai-clash", "bt_openai_clash", "openai"), site)
    env = {**os.environ, "PYTHONPATH": str(site)}
    out = subprocess.run([str(BIN / "bt-companion"), "reasoners"], env=env, capture_output=True, text=True)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1
    assert out.stderr.startswith("error: reasoner backend 'openai' is provided twice")


# -- declarations checked when a backend is registered ---------------------------------------
@dataclass(frozen=True)
class _Opts:
    size: float = setting(1.0, "a size", above=0.0)


class _Good(ReasonerBackend):
    """A backend for these tests."""

    Options: ClassVar[type] = _Opts

    def build(self, options: Any, profile: Any) -> Any:
        return options


def test_in_process_registry_checks_values() -> None:
    registry = BackendRegistry.from_classes({"good": _Good})
    good = registry.get("good")
    assert good.name == "good" and good.options({"size": 2}, "here").size == 2.0
    with pytest.raises(ConfigError, match=r"here: size must be a number > 0, got -1"):
        good.options({"size": -1}, "here")
    with pytest.raises(ConfigError, match=r"here: backend must be one of \['good'\] \(installed\), got 'god'"):
        registry.get("god", "here")


def test_bad_declarations_are_refused() -> None:
    @dataclass(frozen=True)
    class Undeclared:
        size: float = 1.0

    @dataclass(frozen=True)
    class Clash:
        seed: int = setting(0, "a seed the worker already owns")

    class NoDoc(_Good):
        Options = Undeclared

    class Seeds(_Good):
        Options = Clash

    class Named(_Good):
        name = "other"

    with pytest.raises(BackendError, match=r"options \['size'\] need setting"):
        BackendRegistry.from_classes({"x": NoDoc})
    with pytest.raises(BackendError, match=r"options \['seed'\] are profile keys of the worker"):
        BackendRegistry.from_classes({"x": Seeds})
    with pytest.raises(BackendError, match="calls itself 'other'"):
        BackendRegistry.from_classes({"x": Named})
    with pytest.raises(BackendError, match=r"is not a bt_companion\.reasoning\.backends\.ReasonerBackend subclass"):
        BackendRegistry.from_classes({"x": object})  # type: ignore[dict-item]
