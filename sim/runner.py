"""Run one episode: a scenario, a tree and a seed in, the metrics (docs/ARCHITECTURE.md, a contract) out.

The runner builds ``Context(io=SimIO, clock=SimClock, config)`` and the tree runtime; the
runtime's loop ticks the tree and calls ``clock.sleep_until`` for the next tick, which steps
the simulation, so the tree runs in sim time exactly as it would on the robot in ROS time.

What the runner reads from the tree, without the tree knowing (a post-tick hook on the
runtime, after every tick):
- ``/group`` (a ``bt_companion.model.Group``): the believed companion group, scored against
  the ground truth for ``group_id_accuracy`` and ``membership_change_delay_s``. Its member IDs
  are track IDs; in lidar mode they are mapped to ground-truth IDs by matching ``/tracks``
  (if the tree publishes it) to the true positions (Hungarian assignment, 1 m gate); an ID
  that matches nobody counts as a wrong member. In oracle mode track IDs are the true IDs.
  A tree that never writes ``/group`` gets null for both metrics.
- ``/reasoner_stats``: the last value seen; a mapping or an object with ``calls``,
  ``latency_s`` (mean seconds; ``mean_latency_s`` is accepted too) and ``fallback_s``
  (seconds the fallback was in force). Absent: those three metrics are null.

py_trees' blackboard is process-global, so an episode starts by clearing it: run episodes
one after another in a process (or in separate processes), never two at once.

Faults (``faults=``, a ``bt_companion.faults/1`` file or a loaded plan; ``sim/faults.py``) are
handed to the simulation, to the reasoners (``Context.reasoner_filter``) and, for
``tick_overrun``, to the IO. At the end of an episode every reasoner call the faults hold
blocked is let go, so no worker thread outlives the episode on their account (the runner
never waits for a worker thread).

The tree reaches the base only through the command gate (``control/gate.py``, limits from the run
config's ``safety:`` section); its interventions are ``gate_interventions`` and ``gate`` lines of
the decision log. Its collision monitor (``GatedIO.monitor``) judges the standing command again at
every sensor sample, whatever the tree is doing, so a slow tick cannot leave the robot driving
blind; ``tick_overrun`` delays a command before it reaches the gate. ``gate=False`` takes it
away, for tests of the metrics that must be able to collide; no command-line flag or config does.

Every episode keeps a decision log (``bt_companion/decisions.py``); with ``decisions=FILE`` or a
``record_dir`` it is written as ``decisions.jsonl``, its first line a header that
``bt-companion replay`` runs the episode again from. ``reasoner_filter=`` wraps the profiles'
reasoners before the faults do (the replay feeds recorded answers this way).

An episode is a function of (scenario, tree, seed, perception and the other arguments), never of
what ran before it in the process: ``bench --workers 1`` runs episodes one after another in one
process, ``--workers N`` each in a fresh one, and both must agree (as ``replay`` relies on).
Everything the simulation draws comes from generators seeded by the episode's seed; the
process-global ones (Python's ``random``, numpy's legacy ``np.random``, torch's default CPU
generator), which no part of the project uses but a plugin skill might, are seeded from it too
for the episode (:func:`episode_globals`), and they and torch's intra-op thread count are put
back as the caller had them afterwards, so neither the caller nor the next episode sees a change.

Observers (``observers=``, :class:`EpisodeObserver`) watch an episode from outside the tree, as
a recorder on the robot would: every frame the tree (or the gate's monitor) reads, every
command that reaches the base, and, through ``attach``, the simulation's sensor samples and the
runtime's post-tick hooks. ``sim --bag`` records a rosbag2 this way (``sim/bag_recorder.py``).
They only watch: an episode with observers is the same episode without them.

A scenario in which nobody is ever a companion member (no ``group: companion`` and no
``joins: companion`` event) is an error: there would be nothing to score.
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import json
import math
import random
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, ParamSpec, Protocol, TypeVar

import numpy as np
import py_trees
import torch
from scipy.optimize import linear_sum_assignment

from bt_companion.control.gate import gate_io
from bt_companion.decisions import KINDS, DecisionLog
from bt_companion.decisions import SERVICE_KEY as DECISIONS_KEY
from bt_companion.errors import UserError
from bt_companion.io import SensorFrame
from bt_companion.model import Goal, Group, Track, VelocityCommand
from bt_companion.reasoning.service import chain_filters
from bt_companion.sim.faults import FaultPlan, load_faults
from bt_companion.sim.lidar import LidarConfig
from bt_companion.sim.scenario import COMPANION, Scenario, load_scenario
from bt_companion.sim.sim_io import SimClock, SimIO
from bt_companion.sim.simulation import PERCEPTION_MODES, SimConfig, Simulation
from bt_companion.tree.context import Context
from bt_companion.tree.loader import load_tree
from bt_companion.tree.registry import SkillRegistry
from bt_companion.tree.runtime import Runtime

GROUP_KEY = "/group"
GOAL_KEY = "/goal"
GATE_HISTORY = 4096  # gate events kept between ticks: far more than one tick can make
TRACKS_KEY = "/tracks"
REASONER_STATS_KEY = "/reasoner_stats"
MATCH_GATE_M = 1.0


def assign_tracks(tracks: tuple[Track, ...], sim: Simulation) -> dict[int, int]:
    """Track ID -> ground-truth person ID of the present person it sits on (Hungarian, 1 m gate).

    In oracle mode track IDs are the true IDs. A track on nobody is left out.
    """
    if sim.config.perception == "oracle":
        return {tr.id: tr.id for tr in tracks}
    present = [i for i in range(len(sim.ids)) if sim.people.present[i]]
    if not tracks or not present:
        return {}
    rot, trans = sim.robot.world_to_odom()
    truth_xy = sim.people.pos[present] @ rot.T + trans
    txy = np.array([tr.position for tr in tracks])
    cost = np.linalg.norm(txy[:, None, :] - truth_xy[None, :, :], axis=2)
    rows, cols = linear_sum_assignment(cost)
    return {tracks[r].id: sim.ids[present[c]] for r, c in zip(rows, cols, strict=True) if cost[r, c] <= MATCH_GATE_M}


def map_to_truth(ids: frozenset[int], tracks: tuple[Track, ...] | None, sim: Simulation) -> frozenset[int]:
    """Track IDs -> ground-truth person IDs by position (see module doc); unmatched IDs -> negative."""
    if tracks is None or sim.config.perception == "oracle":
        return ids
    by_id = {tr.id: tr for tr in tracks}
    wanted = tuple(by_id[i] for i in ids if i in by_id)
    matched = assign_tracks(wanted, sim)
    return frozenset({-(i + 1) for i in ids if i not in by_id}
                     | {matched.get(tr.id, -(tr.id + 1)) for tr in wanted})


class EpisodeObserver(Protocol):
    """Watches an episode (see the module docstring); ``close`` comes last, however the episode ended."""

    def attach(self, sim: Simulation, runtime: Runtime) -> None:
        """Before the first tick: add sensor-sample listeners or post-tick hooks."""
        ...

    def on_read(self, frame: SensorFrame) -> None:
        """A frame the tree or the gate's monitor read (sim time ``frame.t``)."""
        ...

    def on_command(self, t: float, cmd: VelocityCommand) -> None:
        """A command that reached the base at sim time ``t`` (what the gate let through)."""
        ...

    def close(self, result: dict[str, Any] | None) -> None:
        """The episode's result, or None when it raised."""
        ...


class PostTickObserver(EpisodeObserver):
    """An observer that only adds a post-tick hook (``sim --watch``'s terminal watch); the rest do nothing."""

    def __init__(self, hook: Callable[[Runtime], None]) -> None:
        self.hook = hook

    def attach(self, sim: Simulation, runtime: Runtime) -> None:
        runtime.post_tick.append(self.hook)


class ObservedIO:
    """SimIO with its reads and commands shown to observers; below the gate, so they see what the base sees."""

    def __init__(self, io: SimIO, observers: Sequence[EpisodeObserver]) -> None:
        self.io = io
        self.observers = tuple(observers)

    def read(self) -> SensorFrame:
        frame = self.io.read()
        for observer in self.observers:
            observer.on_read(frame)
        return frame

    def command(self, cmd: VelocityCommand) -> None:
        self.io.command(cmd)
        for observer in self.observers:
            observer.on_command(self.io.sim.t, cmd)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.io, name)


class SimTruth:
    """The simulator's ground truth, as a reasoner that answers from it reads it (``Context.truth``).

    The simulated VLM (``sim/simulated_vlm.py``) asks who, of the tracks it is shown, is a true
    companion now; it runs on the tick's thread, so "now" is the scene's time. ``seed`` is the
    episode's, so its share of wrong answers differs per seed and repeats for the same one.
    """

    def __init__(self, sim: Simulation) -> None:
        self._sim = sim
        self.seed = sim.seed

    def companion_tracks(self, tracks: tuple[Track, ...]) -> frozenset[int]:
        """The IDs of ``tracks`` that sit on a present companion member."""
        companions = self._sim.companions()
        return frozenset(tid for tid, pid in assign_tracks(tuple(tracks), self._sim).items() if pid in companions)


def _vlm_steered(goal: Any) -> bool:
    """The tick's goal came from a VLM's answer: its source is a profile label whose backend is
    not the geometric reasoner (``vlm:openai``), not a fallback, a held value or a fixed cell."""
    source = getattr(goal, "source", None) if isinstance(goal, Goal) else None
    if not isinstance(source, str) or ":" not in source or source.startswith(("geometric", "none", "held")):
        return False
    return not source.split(":", 1)[1].startswith("geometric")


def _loggable(config: Mapping[str, Any] | None) -> dict[str, Any]:
    """The run config as the log keeps it: plain values only (it names key variables, never keys)."""
    return json.loads(json.dumps(dict(config or {}), default=str))


def _stat(obj: Any, *names: str) -> Any:
    for name in names:
        value = obj.get(name) if isinstance(obj, Mapping) else getattr(obj, name, None)
        if value is not None:
            return value
    return None


def _num(value: Any, nd: int = 4) -> float | int | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return None
    return value if isinstance(value, int) else round(float(value), nd)


#: Mixed into the episode's seed for the process-global generators, so that they draw streams
#: of their own, not those of the simulation's generators (``np.random.SeedSequence(seed)``).
GLOBAL_RNG_SALT = 0x6C0BA1


@contextlib.contextmanager
def episode_globals(seed: int) -> Iterator[None]:
    """Seed the process-global generators from ``seed`` for an episode; restore them after.

    Python's ``random``, numpy's legacy global generator and torch's default CPU generator are
    seeded from ``seed`` (see the module docstring); on exit they, and torch's intra-op thread
    count, are as the caller had them, however the episode ended.
    """
    py_state = random.getstate()
    np_state = np.random.get_state()
    torch_state = torch.random.get_rng_state()
    threads = torch.get_num_threads()
    py_seed, np_seed, torch_seed = (int(v) for v in np.random.SeedSequence([seed, GLOBAL_RNG_SALT]).generate_state(3))
    random.seed(py_seed)
    np.random.seed(np_seed)
    torch.random.default_generator.manual_seed(torch_seed)
    try:
        yield
    finally:
        random.setstate(py_state)
        np.random.set_state(np_state)
        torch.random.set_rng_state(torch_state)
        if torch.get_num_threads() != threads:
            torch.set_num_threads(threads)


_P = ParamSpec("_P")
_R = TypeVar("_R")


def _in_episode_globals(fn: Callable[_P, _R]) -> Callable[_P, _R]:
    """``fn`` (which takes a ``seed``) run inside :func:`episode_globals` of that seed."""
    signature = inspect.signature(fn)

    @functools.wraps(fn)
    def wrapper(*args: _P.args, **kwargs: _P.kwargs) -> _R:
        with episode_globals(signature.bind(*args, **kwargs).arguments["seed"]):
            return fn(*args, **kwargs)

    return wrapper


def check_has_companions(sc: Scenario) -> None:
    """UserError if nobody is ever in the companion group (at the start or by a ``joins`` event)."""
    if any(p.group == COMPANION for p in sc.people):
        return
    if any(e.kind == "joins" and e.group == COMPANION for e in sc.events):
        return
    where = sc.source or sc.name
    raise UserError(f"{where}: scenario '{sc.name}' has no companion member (no person with 'group: "
                    f"{COMPANION}' and no 'joins: {COMPANION}' event): there is nobody to accompany or score")


@_in_episode_globals  # the process-global generators are the episode's own (module docstring)
def run_episode(
    scenario: Scenario | str,
    tree: str | Path,
    seed: int,
    perception: str = "oracle",
    *,
    rate_hz: float = 10.0,
    lidar: LidarConfig | None = None,
    config: dict[str, Any] | None = None,
    record_dir: str | Path | None = None,
    sim_config: SimConfig | None = None,
    registry: SkillRegistry | None = None,
    duration_s: float | None = None,
    faults: FaultPlan | str | Path | None = None,
    gate: bool = True,
    decisions: str | Path | DecisionLog | None = None,
    reasoner_filter: Any = None,
    observers: Sequence[EpisodeObserver] = (),
) -> dict[str, Any]:
    """Run one episode and return the metrics as a JSON-ready dict.

    ``duration_s`` (default: the scenario's) shortens a run, for tests; ``registry`` (default:
    the installed entry points) lets tests add their own skills; ``faults``, ``gate`` and
    ``observers``: see the module docstring.
    """
    if perception not in PERCEPTION_MODES:
        raise UserError(f"--perception must be one of {', '.join(PERCEPTION_MODES)}, got '{perception}'")
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    check_has_companions(sc)
    plan = load_faults(faults) if isinstance(faults, (str, Path)) else faults
    base = sim_config or SimConfig()
    cfg = replace(base, perception=perception, lidar=lidar or base.lidar)
    py_trees.blackboard.Blackboard.clear()  # the blackboard is process-global: start each episode clean
    loaded = load_tree(tree, registry=registry)
    if isinstance(decisions, DecisionLog):  # the caller's log (replay reads its entries)
        log, log_path = decisions, decisions.path
    else:
        log_path = Path(decisions) if decisions is not None else (
            Path(record_dir) / "decisions.jsonl" if record_dir is not None else None)
        log = DecisionLog(log_path)
    sim = Simulation(sc, seed, cfg, faults=plan)
    recorder = None
    closed = not observers
    try:
        if record_dir is not None:
            from bt_companion.sim.recorder import Recorder

            recorder = Recorder(sim, Path(record_dir))
        clock = SimClock(sim)
        io: Any = SimIO(sim) if not observers else ObservedIO(SimIO(sim), observers)
        gated = gate_io(io, config, clock, history=GATE_HISTORY) if gate else None
        if gated is not None:
            io = gated
            sim.listeners.append(lambda _sim: gated.monitor())  # the collision monitor, at every sample
        if sim.faults is not None:  # a slow tick holds its command back before the gate sees it, as on a robot
            io = sim.faults.wrap_io(io)
        log.record(0.0, "episode", scenario=sc.name, scenario_file=sc.source, seed=seed, tree=str(tree),
                   perception=perception, rate_hz=rate_hz, duration_s=duration_s, gate=gate,
                   faults_file=plan.source if plan is not None else None, config=_loggable(config))
        context = Context(io=io, clock=clock, config=dict(config or {}),
                          reasoner_filter=chain_filters(reasoner_filter, sim.faults), truth=SimTruth(sim))
        context.services[DECISIONS_KEY] = log
        runtime = Runtime(tree=loaded, context=context, rate_hz=rate_hz)
        if gated is not None:
            gated.decisions = log  # every intervention is a 'gate' line
            runtime.post_tick.append(gated.post_tick)  # the command timeout
        seen: dict[str, Any] = {"stats": None, "group_ever": False, "ticks": 0, "vlm_ticks": 0}

        def after_tick(rt: Runtime) -> None:
            group = rt.blackboard_get(GROUP_KEY)
            tracks = rt.blackboard_get(TRACKS_KEY)
            believed = None
            if isinstance(group, Group):
                seen["group_ever"] = True
                believed = map_to_truth(frozenset(group.members), tracks if isinstance(tracks, tuple) else None,
                                        sim)
            sim.metrics.add_belief(sim.t, believed, sim.companions())
            if recorder is not None:
                recorder.note_belief(sim.t, believed)
            stats = rt.blackboard_get(REASONER_STATS_KEY)
            if stats is not None:
                seen["stats"] = stats
            if sim.faults is not None:
                sim.faults.end_tick()
            seen["ticks"] += 1
            seen["vlm_ticks"] += int(_vlm_steered(rt.blackboard_get(GOAL_KEY)))

        runtime.post_tick.append(after_tick)
        if recorder is not None:
            runtime.post_tick.append(recorder.note_tree)  # what the tree believes, for the video
        for observer in observers:
            observer.attach(sim, runtime)
        wall0 = time.perf_counter()
        stats = runtime.run(duration_s=sc.duration_s if duration_s is None else duration_s)
        wall = time.perf_counter() - wall0
        result: dict[str, Any] = sim.metrics.result(sim.event_list())
        rs = seen["stats"]
        result.update({  # the keys of the Metrics contract (docs/ARCHITECTURE.md), then documented extensions
            "reasoner_calls": _num(_stat(rs, "calls", "reasoner_calls")) if rs is not None else None,
            "reasoner_latency_s": _num(_stat(rs, "latency_s", "mean_latency_s", "reasoner_latency_s"))
            if rs is not None else None,
            "fallback_s": _num(_stat(rs, "fallback_s")) if rs is not None else None,
            "tick_ms_p50": round(stats.tick_ms_p50, 4),
            "tick_ms_p95": round(stats.tick_ms_p95, 4),
            "real_time_factor": round(sim.t / wall, 3) if wall > 0 else None,
            "seed": seed,
            "scenario": sc.name,
            "tree": loaded.name,
            "tree_file": str(loaded.source),
            "perception": perception,
            "lidar_points": cfg.lidar.points if perception == "lidar" else None,
            "duration_s": round(sim.t, 4),
            "ticks": stats.ticks,
            "tick_overruns": stats.overruns,
            "commands": sim.robot.commands,
            "robot_distance_m": round(sim.distance_m, 3),
            "gate_interventions": gated.gate.intervention_count if gated is not None else 0,
            "gate": gate,
            "vlm_steered_frac": round(seen["vlm_ticks"] / seen["ticks"], 4) if seen["ticks"] else 0.0,
            "decisions": str(log_path) if log_path is not None else None,
            "decision_counts": {k: log.count(k) for k in KINDS if k != "episode" and log.count(k)},
            "command_limit_violations": sim.robot.limit_violations,
            "faults_file": plan.source if plan is not None else None,
            "fault_injections": dict(sorted(sim.faults.injected.items())) if sim.faults is not None else {},
        })
        if recorder is not None:
            result["record_dir"] = str(recorder.write(result))
        closed = True  # each observer is closed once: here with the result, else below
        for observer in observers:
            observer.close(result)
        return result
    finally:
        if not closed:
            for observer in observers:
                observer.close(None)
        log.close()
        if sim.faults is not None:
            sim.faults.close()  # let go of reasoner calls a hang fault holds: no thread outlives the episode
        sim.close()
