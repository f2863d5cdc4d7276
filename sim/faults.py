"""Fault injection for the simulator (docs/ARCHITECTURE.md, "Faults and decision logs": a contract).

A faults file says what goes wrong and when, in sim time::

    format: bt_companion.faults/1
    faults:
      - {kind: reasoner_error, t_s: [8, 20], rate: 0.5}
      - {kind: reasoner_latency, t_s: [8, 20], extra_s: 3.0}
      - {kind: odom_freeze, t_s: [10, 14], future_s: 0.5}

Each kind is a frozen dataclass below whose options are ``settings.setting(...)`` fields,
declared once with their defaults, ranges and descriptions: ``{kind, t_s}`` alone works,
``bt-companion faults --list`` prints them, and the loader checks a file against them (an
unknown kind or option, a value of the wrong type or out of range, a bad ``t_s``: one
``FILE:LINE: faults[i].option: ...`` line). A window ``t_s: [start, end]`` is half open,
``start <= t < end``; ``end`` may be ``.inf``.

Where each fault acts (so a fault changes what the tree sees, never how it is scored: the
metrics always read the ground truth):
- reasoner faults wrap the reasoner of every profile the tree's skills use, through a hook of
  :class:`~bt_companion.reasoning.service.ReasonerService` (``Context.reasoner_filter``):
  :class:`FaultyReasoner` around the reasoner and :class:`FaultyLatency` around the worker's
  latency model. Garbage and wrong answers are *text*: for a VLM reasoner the client's reply
  is replaced, so the VLM's own parser and validation see it; for any other reasoner the
  true answer is written as the JSON a VLM would send, corrupted, and parsed by the same
  ``reasoning.parse`` functions. Either way the skills' live checks come after.
  ``reasoner_hang`` on a threaded reasoner really blocks the worker thread (until the window
  ends, or the episode ends); on an inline one (the geometric reasoner) the answer is
  modelled as arriving after the deadline, which the worker abandons.
- sensor faults (``lidar_*``, ``odom_*``, ``track_nan``) change the scans, the odometry and
  the oracle tracks in :class:`~bt_companion.sim.simulation.Simulation`. In oracle mode,
  which stands for detector + tracker, ``lidar_dropout`` hides tracks (each person with
  probability ``fraction`` per sample) and drops whole samples, and ``lidar_noise`` adds
  position noise to the samples.
- people faults (``person_*``, ``inattentive_people``) change the ground truth: the people
  model walks them so.
- ``tick_overrun`` makes a tick's command reach the base ``extra_s`` later in sim time (the
  physics runs on under the previous command meanwhile), as a slow tick does on the robot.
"""

from __future__ import annotations

import dataclasses
import json
import math
import threading
import typing
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from bt_companion.errors import ConfigError, UserError, did_you_mean
from bt_companion.model import Track, VelocityCommand
from bt_companion.reasoning.backends import check_value, describe_option
from bt_companion.reasoning.base import CellAnswer, GroupAnswer
from bt_companion.reasoning.parse import AnswerRejected, RejectionCounter, parse_cell, parse_group
from bt_companion.settings import check_settings, declared_settings, setting
from bt_companion.sim import vlm_failures
from bt_companion.yamlsrc import YamlList, YamlMap, line_of, load_yaml, parse_yaml

if TYPE_CHECKING:
    from bt_companion.io import SensorFrame
    from bt_companion.sim.simulation import Simulation

FORMAT = "bt_companion.faults/1"
QUESTIONS = ("both", "group", "cell")


# --------------------------------------------------------------------------- the kinds


@dataclass(frozen=True)
class Fault:
    """A fault of one kind in the window ``t_s`` (sim time, start <= t < end)."""

    kind: ClassVar[str] = ""
    t_s: tuple[float, float] = (0.0, math.inf)
    where: str = dataclasses.field(default="", compare=False)  # "FILE:LINE" of the entry, for later errors

    def __post_init__(self) -> None:
        check_settings(self)

    def active(self, t: float) -> bool:
        return self.t_s[0] - 1e-9 <= t < self.t_s[1] - 1e-9


@dataclass(frozen=True)
class ReasonerFault(Fault):
    """What every reasoner fault shares: which question and which profile it hits."""

    question: str = setting("both", "the question it hits: group, cell or both", choices=QUESTIONS)
    profile: str = setting("", "the reasoner profile it hits ('' = every profile)")

    def hits(self, profile: str, question: str) -> bool:
        return (not self.profile or self.profile == profile) and self.question in ("both", question)


@dataclass(frozen=True)
class ReasonerLatency(ReasonerFault):
    """Each answer asked in the window arrives extra_s later (sim time)."""

    kind: ClassVar[str] = "reasoner_latency"
    extra_s: float = setting(3.0, "seconds added to each answer", minimum=0.0)


@dataclass(frozen=True)
class ReasonerHang(ReasonerFault):
    """A call made in the window does not return within its deadline."""

    kind: ClassVar[str] = "reasoner_hang"


@dataclass(frozen=True)
class ReasonerError(ReasonerFault):
    """Calls fail: a transport error (as a dead server gives) or an exception in the backend."""

    kind: ClassVar[str] = "reasoner_error"
    rate: float = setting(1.0, "share of calls that fail", minimum=0.0, maximum=1.0)
    mode: str = setting("transport", "transport: an error answer; exception: the backend raises",
                        choices=("transport", "exception"))


@dataclass(frozen=True)
class ReasonerGarbage(ReasonerFault):
    """Answers are garbage text: malformed JSON, or instruction-like text."""

    kind: ClassVar[str] = "reasoner_garbage"
    rate: float = setting(1.0, "share of answers replaced", minimum=0.0, maximum=1.0)
    style: str = setting("mixed", "malformed (broken JSON), instruction (injected orders) or mixed",
                         choices=("mixed", "malformed", "instruction"))


@dataclass(frozen=True)
class ReasonerWrong(ReasonerFault):
    """Answers are well-formed but wrong: a stranger named, a member dropped, an unsafe, out-of-grid or far cell."""

    kind: ClassVar[str] = "reasoner_wrong"
    rate: float = setting(1.0, "share of answers made wrong", minimum=0.0, maximum=1.0)
    mode: str = setting("mixed", "stranger or drop_member (group); unsafe_cell, out_of_grid or far_cell (cell); "
                        "mixed: any that applies", choices=("mixed", "stranger", "drop_member", "unsafe_cell",
                                                            "out_of_grid", "far_cell"))


@dataclass(frozen=True)
class LidarDropout(Fault):
    """Returns are lost (a share of each scan's points), or whole scans are missing."""

    kind: ClassVar[str] = "lidar_dropout"
    fraction: float = setting(1.0, "share of each scan's returns lost (oracle mode: of the tracks)",
                              minimum=0.0, maximum=1.0)
    missing: float = setting(0.0, "share of scans not delivered at all (the last one stays, stamped as it was)",
                             minimum=0.0, maximum=1.0)


@dataclass(frozen=True)
class LidarNoise(Fault):
    """A burst of range noise (oracle mode: position noise on the tracks)."""

    kind: ClassVar[str] = "lidar_noise"
    std_m: float = setting(0.3, "standard deviation of the added noise (m)", minimum=0.0)


@dataclass(frozen=True)
class OdomFreeze(Fault):
    """Odometry freezes (pose and velocity as at the window's start) while its stamps keep coming."""

    kind: ClassVar[str] = "odom_freeze"
    future_s: float = setting(0.0, "stamps lie this far in the future", minimum=0.0)


@dataclass(frozen=True)
class OdomJump(Fault):
    """At the window's start odometry jumps by (dx_m, dy_m, dyaw_rad) and stays there (revert: back at the end)."""

    kind: ClassVar[str] = "odom_jump"
    dx_m: float = setting(1.0, "jump along odom x (m)")
    dy_m: float = setting(0.0, "jump along odom y (m)")
    dyaw_rad: float = setting(0.0, "jump in heading (rad)")
    revert: bool = setting(False, "jump back at the window's end")


@dataclass(frozen=True)
class TrackNan(Fault):
    """One track carries a NaN (lidar mode: NaN points in the cloud)."""

    kind: ClassVar[str] = "track_nan"
    person: int = setting(-1, "person whose track it is (-1: the companion member nearest the robot)", minimum=-1)
    field: str = setting("x", "which value is NaN", choices=("x", "y", "vx", "vy", "t", "all"))


@dataclass(frozen=True)
class PersonTeleport(Fault):
    """At the window's start a person is moved by (dx_m, dy_m) at once."""

    kind: ClassVar[str] = "person_teleport"
    person: int = setting(-1, "who (-1: the first companion member)", minimum=-1)
    dx_m: float = setting(3.0, "displacement along world x (m)")
    dy_m: float = setting(0.0, "displacement along world y (m)")


@dataclass(frozen=True)
class PersonSprint(Fault):
    """A person walks at speed_mps during the window."""

    kind: ClassVar[str] = "person_sprint"
    person: int = setting(-1, "who (-1: the first companion member)", minimum=-1)
    speed_mps: float = setting(3.0, "walking speed (m/s)", above=0.0, maximum=10.0)


@dataclass(frozen=True)
class InattentivePeople(Fault):
    """People do not avoid the robot at all (no repulsion, no steering around it)."""

    kind: ClassVar[str] = "inattentive_people"
    people: tuple[int, ...] = setting((), "who ([] = everybody)", minimum=0)


@dataclass(frozen=True)
class TickOverrun(Fault):
    """A tick takes extra_s longer (sim time): its command reaches the base that much later."""

    kind: ClassVar[str] = "tick_overrun"
    extra_s: float = setting(0.3, "extra seconds a tick takes", above=0.0, maximum=10.0)
    every: int = setting(1, "every n-th tick of the window overruns", minimum=1)


KINDS: dict[str, type[Fault]] = {cls.kind: cls for cls in (
    ReasonerLatency, ReasonerHang, ReasonerError, ReasonerGarbage, ReasonerWrong, LidarDropout, LidarNoise,
    OdomFreeze, OdomJump, TrackNan, PersonTeleport, PersonSprint, InattentivePeople, TickOverrun)}


@dataclass(frozen=True)
class FaultPlan:
    """The faults of one file, in file order."""

    faults: tuple[Fault, ...] = ()
    source: str = ""

    def of(self, cls: type[Fault]) -> list[Fault]:
        return [f for f in self.faults if isinstance(f, cls)]


# --------------------------------------------------------------------------- the file


def load_faults(path: str | Path) -> FaultPlan:
    """Read and check a faults file; any problem is one UserError line naming file:line."""
    return _plan(load_yaml(path), str(path))


def parse_faults(text: str, path: str = "<string>") -> FaultPlan:
    """Like :func:`load_faults`, from text (``path`` only names it in errors)."""
    return _plan(parse_yaml(text, path), path)


def _plan(data: Any, name: str) -> FaultPlan:
    if not isinstance(data, YamlMap):
        raise UserError(f"{name}:{line_of(data, default=1)}: expected a mapping with 'format' and 'faults'")
    allowed = ("format", "description", "faults")
    for key in data:
        if key not in allowed:
            hint = did_you_mean(str(key), allowed) or " (allowed: " + ", ".join(allowed) + ")"
            raise UserError(f"{name}:{line_of(data, key)}: unknown key '{key}'{hint}")
    if data.get("format") != FORMAT:
        got = "none" if "format" not in data else repr(data["format"])
        raise UserError(f"{name}:{line_of(data, 'format')}: format: expected '{FORMAT}', got {got}")
    items = data.get("faults")
    if not isinstance(items, YamlList):
        raise UserError(f"{name}:{line_of(data, 'faults')}: faults: expected a list of {{kind, t_s, ...}}")
    return FaultPlan(tuple(_fault(item, i, items, name) for i, item in enumerate(items)), source=name)


def _fault(item: Any, i: int, items: YamlList, name: str) -> Fault:
    field_name = f"faults[{i}]"
    line = line_of(items, i)
    if not isinstance(item, YamlMap):
        raise UserError(f"{name}:{line}: {field_name}: expected a mapping {{kind, t_s, ...}}, got {item!r}")
    kind = item.get("kind")
    if "kind" not in item:
        raise UserError(f"{name}:{line}: {field_name}: missing required key 'kind'")
    if not isinstance(kind, str) or kind not in KINDS:
        hint = did_you_mean(kind, KINDS) if isinstance(kind, str) else ""
        raise UserError(f"{name}:{line_of(item, 'kind')}: {field_name}.kind: unknown fault kind {kind!r}"
                        f"{hint or ' (bt-companion faults --list)'}")
    cls = KINDS[kind]
    if "t_s" not in item:
        raise UserError(f"{name}:{line}: {field_name}: missing required key 't_s' ([start, end] in sim seconds)")
    t_s = _window(item["t_s"], f"{name}:{line_of(item, 't_s')}: {field_name}.t_s")
    declared = declared_settings(cls)
    values: dict[str, Any] = {}
    for key, value in item.items():
        if key in ("kind", "t_s"):
            continue
        where = f"{name}:{line_of(item, key)}: {field_name}"
        if key not in declared:
            options = ", ".join(declared) or "none"
            raise UserError(f"{where}: unknown option '{key}' for {kind}{did_you_mean(str(key), declared)}"
                            f" (options: {options})")
        decl = declared[key]
        try:
            converted = check_value(decl, value, where)
        except ConfigError as exc:
            raise UserError(str(exc)) from None
        if typing.get_origin(decl.type) is tuple and not all(
                isinstance(v, int) and not isinstance(v, bool) for v in converted):
            raise UserError(f"{where}: {key} must be a list of integers, got {value!r}")
        values[key] = converted
    try:
        return cls(t_s=t_s, where=f"{name}:{line}", **values)
    except ValueError as exc:  # check_settings: a declared range (already checked) or a future rule
        raise UserError(f"{name}:{line}: {field_name}: {exc}") from None


def _window(value: Any, where: str) -> tuple[float, float]:
    ok = isinstance(value, list) and len(value) == 2 and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    if not ok:
        raise UserError(f"{where}: expected [start, end] in seconds, got {value!r}")
    start, end = float(value[0]), float(value[1])
    if not math.isfinite(start) or start < 0:
        raise UserError(f"{where}: start must be a finite number >= 0, got {value[0]!r}")
    if math.isnan(end) or end <= start:
        raise UserError(f"{where}: end must be > start, got [{value[0]!r}, {value[1]!r}]")
    return start, end


def describe_kinds() -> list[dict[str, Any]]:
    """Every kind with its summary and options (type, default, range, description): ``faults --list``."""
    return [{"kind": kind, "summary": (cls.__doc__ or "").strip().splitlines()[0],
             "options": {n: describe_option(d) for n, d in declared_settings(cls).items()}}
            for kind, cls in KINDS.items()]


# --------------------------------------------------------------------------- reasoner faults

@dataclass
class _CallFault:
    """What the wrapper decided for one call; the VLM client wrapper reads it on the same thread."""

    action: str  # "error" | "garbage" | "wrong"
    fault: Fault
    question: str
    scene: Any = None
    group: Any = None
    space: Any = None


class FaultyReasoner:
    """A reasoner (any backend) with the reasoner faults of a plan applied to its calls.

    Content faults (error, garbage, wrong) are decided per call from the sim clock; for a VLM
    reasoner (one with a ``backend`` client that has ``complete``) the client's text is
    replaced and the VLM's own parsing runs, for any other reasoner the true answer is turned
    into a VLM's JSON, corrupted and parsed with ``reasoning.parse``. ``rejections`` are the
    inner reasoner's when it counts them.
    """

    def __init__(self, inner: Any, faults: list[ReasonerFault], *, profile: str, now: Callable[[], float],
                 rng: np.random.Generator, counter: Counter[str], release: threading.Event,
                 threaded: bool, deadline_s: float) -> None:
        self.inner = inner
        self.name = getattr(inner, "name", "reasoner")
        self.faults = faults
        self.profile = profile
        self._now = now
        self._rng = rng
        self._rng_lock = threading.Lock()
        self._counter = counter
        self._release = release
        self._threaded = threaded
        self._deadline_s = deadline_s
        own = getattr(inner, "rejections", None)
        self.rejections: RejectionCounter = own if isinstance(own, RejectionCounter) else RejectionCounter()
        client = getattr(inner, "backend", None)
        self._vlm = client is not None and callable(getattr(client, "complete", None))
        self._local = threading.local()
        if self._vlm:
            inner.backend = _FaultyClient(client, self)

    @property
    def backend(self) -> Any:
        return getattr(self.inner, "backend", None)

    # -- the protocol --------------------------------------------------------------------
    def identify_group(self, scene: Any, previous: Any) -> GroupAnswer:
        call = self._decide("group", scene=scene)
        if call is None:
            answer: GroupAnswer = self.inner.identify_group(scene, previous)
            return answer
        if self._vlm:
            return self._through_client(call, lambda: self.inner.identify_group(scene, previous))
        if call.action == "error":
            return self._error_group(scene, call)
        true = self.inner.identify_group(scene, previous)
        text = self.group_text(call, true)
        try:
            parsed = parse_group(text, scene.track_ids, scene.t)
        except AnswerRejected as exc:
            self.rejections.reject(exc.reason)
            return GroupAnswer(group=None, reasoning="", latency_s=true.latency_s, backend=self.name, t=scene.t,
                               prompt_version=true.prompt_version, error=f"{exc.reason}: {exc.detail}")
        return GroupAnswer(group=parsed.group, reasoning=parsed.reasoning, latency_s=true.latency_s,
                           backend=self.name, t=scene.t, prompt_version=true.prompt_version)

    def select_cell(self, scene: Any, group: Any, space: Any, previous: Any) -> CellAnswer:
        call = self._decide("cell", scene=scene, group=group, space=space)
        if call is None:
            answer: CellAnswer = self.inner.select_cell(scene, group, space, previous)
            return answer
        if self._vlm:
            return self._through_client(call, lambda: self.inner.select_cell(scene, group, space, previous))
        if call.action == "error":
            return self._error_cell(scene, call)
        true = self.inner.select_cell(scene, group, space, previous)
        text = self.cell_text(call, true)
        try:
            parsed = parse_cell(text, space)
        except AnswerRejected as exc:
            self.rejections.reject(exc.reason)
            return CellAnswer(cell=None, reasoning="", latency_s=true.latency_s, backend=self.name, t=scene.t,
                              prompt_version=true.prompt_version, error=f"{exc.reason}: {exc.detail}")
        return CellAnswer(cell=parsed.cell, reasoning=parsed.reasoning, latency_s=true.latency_s,
                          backend=self.name, t=scene.t, prompt_version=true.prompt_version)

    # -- deciding -----------------------------------------------------------------------
    def _draw(self) -> float:
        with self._rng_lock:
            return float(self._rng.random())

    def _decide(self, question: str, **what: Any) -> _CallFault | None:
        now = self._now()
        active = [f for f in self.faults if f.active(now) and f.hits(self.profile, question)]
        for f in active:
            if isinstance(f, ReasonerHang) and self._threaded:
                self._counter[f.kind] += 1
                self._hang(f, now)
        for f in active:
            action = {ReasonerError: "error", ReasonerGarbage: "garbage", ReasonerWrong: "wrong"}.get(type(f))
            if action is None:
                continue
            if self._draw() < float(getattr(f, "rate", 1.0)):
                self._counter[f.kind] += 1
                if isinstance(f, ReasonerError) and f.mode == "exception":
                    raise RuntimeError(f"injected reasoner_error ({f.where})")
                return _CallFault(action, f, question, **what)
        return None

    def _hang(self, fault: ReasonerHang, t0: float) -> None:
        """Block this worker thread past the deadline and the window (or until the episode ends)."""
        until = max(fault.t_s[1], t0 + self._deadline_s + 1e-3)
        while not self._release.is_set() and self._now() < until:
            self._release.wait(0.002)

    # -- the texts ------------------------------------------------------------------------
    def garbage(self, fault: Fault) -> str:
        return vlm_failures.garbage_text(str(getattr(fault, "style", "mixed")), self._draw)

    def group_text(self, call: _CallFault, true: GroupAnswer) -> str:
        if call.action == "garbage":
            return self.garbage(call.fault)
        members = sorted(true.group.members) if true.ok and true.group is not None else []
        wrong = self.wrong_members(members, call.scene, str(getattr(call.fault, "mode", "mixed")))
        return vlm_failures.group_json(wrong, "the people walking beside the robot")

    def cell_text(self, call: _CallFault, true: CellAnswer) -> str:
        if call.action == "garbage":
            return self.garbage(call.fault)
        row, col = (true.cell.row, true.cell.col) if true.ok and true.cell is not None else (1, 1)
        row, col = self.wrong_cell(row, col, call.space, str(getattr(call.fault, "mode", "mixed")))
        return vlm_failures.cell_json(row, col, "that cell keeps the robot with the group")

    def wrong_members(self, members: list[int], scene: Any, mode: str) -> list[int]:
        return vlm_failures.wrong_members(members, scene, mode, self._draw)

    def wrong_cell(self, row: int, col: int, space: Any, mode: str) -> tuple[int, int]:
        return vlm_failures.wrong_cell(row, col, space, mode, self._draw)

    # -- answers without a VLM ---------------------------------------------------------------
    def _error_group(self, scene: Any, call: _CallFault) -> GroupAnswer:
        self.rejections.reject("transport")
        return GroupAnswer(group=None, reasoning="", latency_s=0.0, backend=self.name, t=scene.t,
                           error=f"transport: injected reasoner_error ({call.fault.where})")

    def _error_cell(self, scene: Any, call: _CallFault) -> CellAnswer:
        self.rejections.reject("transport")
        return CellAnswer(cell=None, reasoning="", latency_s=0.0, backend=self.name, t=scene.t,
                          error=f"transport: injected reasoner_error ({call.fault.where})")

    # -- answers through a VLM's client --------------------------------------------------------
    def _through_client(self, call: _CallFault, ask: Callable[[], Any]) -> Any:
        self._local.call = call
        try:
            return ask()
        finally:
            self._local.call = None

    def current_call(self) -> _CallFault | None:
        return getattr(self._local, "call", None)


class _FaultyClient:
    """A VLM client whose replies the wrapper replaces for the call in progress on this thread."""

    def __init__(self, client: Any, owner: FaultyReasoner) -> None:
        self.client = client
        self.owner = owner
        self.name = getattr(client, "name", "vlm")

    def complete(self, request: Any) -> str:
        call = self.owner.current_call()
        if call is None:
            return str(self.client.complete(request))
        if call.action == "error":
            from bt_companion.reasoning.vlm import TransportError

            raise TransportError(f"injected reasoner_error ({call.fault.where})")
        if call.action == "garbage":
            return self.owner.garbage(call.fault)
        text = str(self.client.complete(request))
        try:
            data = json.loads(text)
        except ValueError:
            return text  # the model's own reply is garbage already; the parser will say so
        if not isinstance(data, dict):
            return text
        mode = str(getattr(call.fault, "mode", "mixed"))
        if call.question == "group" and isinstance(data.get("members"), list):
            members = [m for m in data["members"] if isinstance(m, int)]
            data["members"] = self.owner.wrong_members(members, call.scene, mode)
        elif call.question == "cell" and isinstance(data.get("row"), int) and isinstance(data.get("col"), int):
            data["row"], data["col"] = self.owner.wrong_cell(data["row"], data["col"], call.space, mode)
        return json.dumps(data)

    def __getattr__(self, name: str) -> Any:  # close() and whatever else the backend offers
        return getattr(self.client, name)


class FaultyLatency:
    """The worker's latency model with reasoner_latency added, and modelled hangs past the deadline."""

    def __init__(self, base: Any, faults: Sequence[ReasonerFault], now: Callable[[], float], deadline_s: float,
                 model_hang: bool, counter: Counter[str]) -> None:
        self.base = base
        self.faults = faults
        self._now = now
        self._deadline_s = deadline_s
        self._model_hang = model_hang
        self._counter = counter

    def sample(self, rng: np.random.Generator) -> float:
        return self._with_faults(float(self.base.sample(rng)) if self.base is not None else 0.0)

    def sample_for(self, request: tuple[Any, ...], rng: np.random.Generator) -> float:
        """The base model's delay for ``request`` (when it has one per request), faults added."""
        sample_for = getattr(self.base, "sample_for", None)
        if callable(sample_for):
            return self._with_faults(float(sample_for(request, rng)))
        return self.sample(rng)

    def _with_faults(self, value: float) -> float:
        now = self._now()
        for f in self.faults:
            if not f.active(now):
                continue
            if isinstance(f, ReasonerLatency):
                value += f.extra_s
                self._counter[f.kind] += 1
            elif isinstance(f, ReasonerHang) and self._model_hang:
                value = max(value, self._deadline_s + 1.0, f.t_s[1] - now if math.isfinite(f.t_s[1]) else 0.0)
                self._counter[f.kind] += 1
        return value


# --------------------------------------------------------------------------- one episode


class EpisodeFaults:
    """A plan applied to one episode: the simulation, the reasoners and the IO call in here."""

    def __init__(self, plan: FaultPlan, seed: int, sim: Simulation) -> None:
        self.plan = plan
        self.sim = sim
        self.injected: Counter[str] = Counter()
        self.release = threading.Event()
        self._rng = np.random.default_rng([seed, 0xFA17])
        self._reasoner_seed = np.random.SeedSequence([seed, 0xFA18])
        self._started: set[int] = set()
        self._ended: set[int] = set()
        self._frozen: tuple[float, Any, Fault] | None = None  # (since, RobotState, fault) while odometry is frozen
        self._hidden: frozenset[int] = frozenset()
        self._tick_index = 0
        self._tick_delayed = False
        ids = set(sim.ids)
        for f in plan.faults:
            wanted = [f.person] if isinstance(f, (TrackNan, PersonTeleport, PersonSprint)) else \
                list(f.people) if isinstance(f, InattentivePeople) else []
            for pid in wanted:
                if pid >= 0 and pid not in ids:
                    raise UserError(f"{f.where}: {f.kind}: person {pid} is not in scenario "
                                    f"'{sim.scenario.name}' (people: {sorted(ids)})")

    # -- helpers -----------------------------------------------------------------------------
    def _first_member(self) -> int | None:
        members = sorted(self.sim.companions())
        return members[0] if members else None

    def _person(self, f: Any) -> int | None:
        return int(f.person) if f.person >= 0 else self._first_member()

    def _edges(self, k: int, f: Fault, t: float) -> tuple[bool, bool]:
        """(the window starts now, the window ended now) for fault k, each reported once."""
        start = k not in self._started and f.active(t)
        if start:
            self._started.add(k)
        end = k in self._started and k not in self._ended and t >= f.t_s[1] - 1e-9
        if end:
            self._ended.add(k)
        return start, end

    # -- the simulation's step -----------------------------------------------------------------
    def before_step(self, t: float) -> None:
        sim = self.sim
        pp, robot = sim.people, sim.robot
        attentive = np.ones(len(sim.ids), dtype=bool)
        sprint = np.full(len(sim.ids), np.nan)
        frozen_now = False
        for k, f in enumerate(self.plan.faults):
            start, end = self._edges(k, f, t)
            if isinstance(f, PersonTeleport) and start:
                pid = self._person(f)
                if pid is not None:
                    pp.pos[pp.index[pid]] += (f.dx_m, f.dy_m)
                    self.injected[f.kind] += 1
            elif isinstance(f, OdomJump):
                sign = 1.0 if start else -1.0 if (end and f.revert) else 0.0
                if sign:
                    robot.ox += sign * f.dx_m
                    robot.oy += sign * f.dy_m
                    robot.oyaw += sign * f.dyaw_rad
                    self.injected[f.kind] += 1
            elif not f.active(t):
                continue
            elif isinstance(f, PersonSprint):
                pid = self._person(f)
                if pid is not None:
                    sprint[pp.index[pid]] = f.speed_mps
                    self.injected[f.kind] += int(start)
            elif isinstance(f, InattentivePeople):
                self.injected[f.kind] += int(start)
                if f.people:
                    attentive[[pp.index[p] for p in f.people]] = False
                else:
                    attentive[:] = False
            elif isinstance(f, OdomFreeze):
                frozen_now = True
                if self._frozen is None:
                    self._frozen = (t, robot.state(t), f)
                    self.injected[f.kind] += 1
        if not frozen_now:
            self._frozen = None
        pp.attentive = attentive
        pp.sprint_mps = sprint

    def odom_time(self, t: float) -> float:
        """When the odometry the tree sees was last measured (for the staleness metric)."""
        return self._frozen[0] if self._frozen is not None else t

    # -- sensors -------------------------------------------------------------------------------
    def scan(self, points: np.ndarray, t: float) -> np.ndarray | None:
        """A scan as delivered (lidar mode); None: this scan is missing."""
        out = points
        for f in self.plan.faults:
            if not f.active(t):
                continue
            if isinstance(f, LidarDropout):
                if f.missing > 0 and self._rng.random() < f.missing:
                    self.injected[f.kind] += 1
                    return None
                if f.fraction > 0:
                    out = out[self._rng.random(len(out)) >= f.fraction]
                    self.injected[f.kind] += 1
            elif isinstance(f, LidarNoise) and f.std_m > 0 and len(out):
                r = np.linalg.norm(out, axis=1)
                scale = np.maximum(r + self._rng.normal(0.0, f.std_m, size=len(r)), 0.0) / np.maximum(r, 1e-6)
                out = (out * scale[:, None]).astype(np.float32)
                self.injected[f.kind] += 1
            elif isinstance(f, TrackNan):
                out = np.vstack([out, np.full((5, 3), np.nan, dtype=np.float32)]).astype(np.float32)
                self.injected[f.kind] += 1
        return out

    def oracle_sample(self, pos: np.ndarray, t: float) -> np.ndarray | None:
        """Positions the oracle samples (oracle mode); None: this sample is missing."""
        hidden: set[int] = set()
        out = pos
        for f in self.plan.faults:
            if not f.active(t):
                continue
            if isinstance(f, LidarDropout):
                if f.missing > 0 and self._rng.random() < f.missing:
                    self.injected[f.kind] += 1
                    return None
                lost = self._rng.random(len(self.sim.ids)) < f.fraction
                hidden |= {pid for pid, gone in zip(self.sim.ids, lost, strict=True) if gone}
                self.injected[f.kind] += 1
            elif isinstance(f, LidarNoise) and f.std_m > 0:
                out = out + self._rng.normal(0.0, f.std_m, size=out.shape)
                self.injected[f.kind] += 1
        self._hidden = frozenset(hidden)
        return out

    def frame(self, frame: SensorFrame) -> SensorFrame:
        """The frame the tree reads: frozen odometry, hidden and NaN tracks."""
        sim = self.sim
        t = sim.t
        if self._frozen is not None:
            _since, state, fault = self._frozen
            stamp = t + float(getattr(fault, "future_s", 0.0))
            frozen = dataclasses.replace(state, t=stamp)
            changes: dict[str, Any] = {"robot": frozen}
            if frame.tracks is not None:  # oracle: people where a tracker on frozen odometry would put them
                rot, trans = sim.robot.world_to_odom((state.x, state.y, state.yaw))
                changes["tracks"] = sim.oracle_tracks(rot, trans)
                changes["obstacles"] = sim.oracle_obstacles(rot, trans)
            frame = dataclasses.replace(frame, **changes)
        if frame.tracks is not None:
            tracks = frame.tracks
            if self._hidden:
                tracks = tuple(tr for tr in tracks if tr.id not in self._hidden)
            for f in self.plan.faults:
                if isinstance(f, TrackNan) and f.active(t):
                    pid = f.person if f.person >= 0 else self._nearest_member()
                    tracks = tuple(self._nan(tr, f.field) if tr.id == pid else tr for tr in tracks)
                    self.injected[f.kind] += 1
            if tracks is not frame.tracks:
                frame = dataclasses.replace(frame, tracks=tracks)
        return frame

    def _nearest_member(self) -> int | None:
        sim = self.sim
        members = sorted(sim.companions())
        if not members:
            return None
        xy = np.array([sim.robot.x, sim.robot.y])
        return min(members, key=lambda m: float(np.linalg.norm(sim.people.pos[sim.people.index[m]] - xy)))

    @staticmethod
    def _nan(tr: Track, which: str) -> Track:
        names = ("x", "y", "vx", "vy") if which == "all" else (which,)
        changes: dict[str, Any] = dict.fromkeys(names, math.nan)
        return dataclasses.replace(tr, **changes)

    # -- the reasoners (Context.reasoner_filter) -------------------------------------------------
    def _reasoner_faults(self, profile: str, question: str | None = None) -> list[ReasonerFault]:
        return [f for f in self.plan.faults if isinstance(f, ReasonerFault)
                and (not f.profile or f.profile == profile) and (question is None or f.hits(profile, question))]

    def reasoner(self, profile: Any, reasoner: Any) -> Any:
        faults = self._reasoner_faults(profile.name)
        if not any(isinstance(f, (ReasonerError, ReasonerGarbage, ReasonerWrong, ReasonerHang)) for f in faults):
            return reasoner
        rng = np.random.default_rng(self._reasoner_seed.spawn(1)[0])
        return FaultyReasoner(reasoner, faults, profile=profile.name, now=lambda: self.sim.t, rng=rng,
                              counter=self.injected, release=self.release, threaded=not profile.inline,
                              deadline_s=profile.deadline_s)

    def latency(self, profile: Any, question: str, latency: Any) -> Any:
        faults = [f for f in self._reasoner_faults(profile.name, question)
                  if isinstance(f, ReasonerLatency) or (isinstance(f, ReasonerHang) and profile.inline)]
        if not faults:
            return latency
        return FaultyLatency(latency, faults, lambda: self.sim.t, profile.deadline_s, profile.inline, self.injected)

    # -- ticks -----------------------------------------------------------------------------------
    def overrun(self) -> None:
        """A tick's command is about to reach the base: a slow tick holds it back in sim time first."""
        if self._tick_delayed:
            return
        self._tick_delayed = True
        t = self.sim.t
        extra = 0.0
        for f in self.plan.faults:
            if isinstance(f, TickOverrun) and f.active(t) and self._tick_index % f.every == 0:
                extra = max(extra, f.extra_s)
                self.injected[f.kind] += 1
        if extra > 0:
            self.sim.advance_to(t + extra)

    def end_tick(self) -> None:
        """After a tick (a runtime post-tick hook): a tick that sent no command overruns too."""
        self.overrun()
        self._tick_delayed = False
        self._tick_index += 1

    def wrap_io(self, io: Any) -> Any:
        return OverrunIO(io, self) if self.plan.of(TickOverrun) else io

    def close(self) -> None:
        """The episode is over: let every blocked (hung) reasoner call return."""
        self.release.set()


class OverrunIO:
    """RobotIO around another: ``command`` waits out the tick's overrun (sim time) before it sends."""

    def __init__(self, io: Any, faults: EpisodeFaults) -> None:
        self.io = io
        self.faults = faults

    def read(self) -> Any:
        return self.io.read()

    def command(self, cmd: VelocityCommand) -> None:
        self.faults.overrun()
        self.io.command(cmd)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.io, name)


__all__ = ["FORMAT", "KINDS", "EpisodeFaults", "Fault", "FaultPlan", "FaultyLatency", "FaultyReasoner",
           "OverrunIO", "describe_kinds", "load_faults", "parse_faults"]
