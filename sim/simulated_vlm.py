"""The ``simulated`` reasoner backend: a VLM with the paper's accuracy and latency, answering from the sim's truth.

Why: the paper's headline results are about a slow, imperfect VLM inside the loop, and no
real VLM can run here (no network, no GPU). This backend is what the paper measured, in sim
time: a client that *knows* the answer (the true companion group; for the cell, the cell the
geometric reasoner chooses for the group it is asked about, which the ``eval-cells`` checker
accepts by construction) and gets a configured share of answers wrong the way VLMs do
(``sim/vlm_failures.py``: a member dropped, a stranger added, an unsafe or out-of-grid or far
cell, malformed JSON, instruction-like text). Its replies are *text*, read by the same
:class:`~bt_companion.reasoning.vlm.VlmReasoner` as a real backend's: the same prompts, the same
strict parsing, then the same live checks, evidence and fallbacks in the skills. Only the
pictures are not rendered (nobody looks at them), so it costs about a millisecond a call and
runs inline on the tick's thread, deterministically; its latency is the profile's latency
model, in sim time, released by the worker like any other answer.

Options (a contract, docs/ARCHITECTURE.md "Reasoners")::

    reasoners:
      vlm:    {backend: simulated, preset: gemini-2.5-flash}       # 98 %, 2.97 s (lognormal, cv 0.25)
      noisy:  {backend: simulated, accuracy: 0.9, latency: 2.77}   # any accuracy and latency model
      groups: {backend: simulated, preset: paper-group-size}       # 89 %, 1.07 s at 3 .. 2.77 s at 12

``preset`` sets ``accuracy`` and ``latency`` from the paper's VLM table (30 scenes, 5-10
people); an explicit ``accuracy`` or ``latency`` beside it wins. ``paper-group-size`` is the
model the paper used for its group-size study (Gemini 2.5 Flash Lite, 89 %), with the latency
growing with the size of the group asked about. ``failures`` says how a wrong answer fails:
``mixed`` (default: half the wrong answers are well-formed but wrong, half are garbage text),
``wrong`` or ``garbage``. The accuracy is the share of answers that are correct, for each of
the two questions; the paper reports one accuracy per model (of the cell choice), so both
questions use it. Draws come from a generator seeded by the episode's and the profile's seeds.

The truth comes from ``Context.truth`` (``sim/runner.py``: :class:`~bt_companion.sim.runner.SimTruth`);
on a robot there is none and the profile is refused when it is built.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from bt_companion.errors import ConfigError
from bt_companion.model import Track
from bt_companion.reasoning.backends import ProfileInfo, ReasonerBackend
from bt_companion.reasoning.geometric import GeometricReasoner
from bt_companion.reasoning.profiles import PAPER_LATENCY_CV, PAPER_LATENCY_S, GroupSizeLatency, LatencyModel
from bt_companion.reasoning.vlm import VlmReasoner, VlmRequest
from bt_companion.settings import setting
from bt_companion.sim import vlm_failures

#: The paper's accuracy (share of successful answers) per model; latencies are profiles.PAPER_LATENCY_S.
PAPER_ACCURACY = {
    "gemini-2.5-flash": 0.98,
    "gpt-4.1": 0.96,
    "gemini-2.5-flash-lite": 0.89,
    "gpt-4.1-mini": 0.87,
    "qwen2.5-vl-7b": 0.72,
}
GROUP_SIZE_PRESET = "paper-group-size"
#: The model of the paper's group-size study ("we select Gemini 2.5 Flash Lite for the remaining evaluations").
GROUP_SIZE_MODEL = "gemini-2.5-flash-lite"
PRESETS = (*PAPER_ACCURACY, GROUP_SIZE_PRESET)
FAILURES = ("mixed", "wrong", "garbage")
_SALT = {"group": 0x9E11, "cell": 0xCE11}


class Truth(Protocol):
    """What the simulated VLM reads of the simulator (``sim/runner.py`` SimTruth)."""

    seed: int

    def companion_tracks(self, tracks: tuple[Track, ...]) -> frozenset[int]: ...


@dataclass(frozen=True)
class SimulatedOptions:
    """The simulated VLM's options (the profile's ``latency`` is the worker's, as for every backend)."""

    preset: str | None = setting(None, "the paper's model whose accuracy and latency to use", choices=PRESETS)
    accuracy: float | None = setting(None, "share of correct answers (default: the preset's, else 1)",
                                     minimum=0.0, maximum=1.0)
    failures: str = setting("mixed", "how wrong answers fail: wrong (well-formed), garbage (text), or mixed",
                            choices=FAILURES)

    def resolved_accuracy(self) -> float:
        if self.accuracy is not None:
            return float(self.accuracy)
        if self.preset is None:
            return 1.0
        return PAPER_ACCURACY[GROUP_SIZE_MODEL if self.preset == GROUP_SIZE_PRESET else self.preset]


def preset_latency(preset: str | None) -> Any:
    """The latency model of a preset (lognormal about the paper's mean), or None without one."""
    if preset is None:
        return None
    if preset == GROUP_SIZE_PRESET:
        return GroupSizeLatency()
    mean = PAPER_LATENCY_S[preset]
    return LatencyModel(dist="lognormal", mean_s=mean, std_s=PAPER_LATENCY_CV * mean)


class SimulatedClient:
    """The "model": the true answer as JSON text, or, at the configured rate, a wrong one."""

    sees_images = False  # the VlmReasoner renders no pictures for it

    def __init__(self, truth: Truth, options: SimulatedOptions, seed: int, name: str = "simulated") -> None:
        self.name = name
        self.truth = truth
        self.accuracy = options.resolved_accuracy()
        self.failures = options.failures
        self._rngs = {q: np.random.default_rng([int(truth.seed), int(seed), salt]) for q, salt in _SALT.items()}
        self._lock = threading.Lock()
        self._cells = GeometricReasoner()  # the correct cell: the one the eval-cells checker accepts
        self.wrong_answers: dict[str, int] = {}

    def complete(self, request: VlmRequest) -> str:
        question = "group" if request.schema_name == "companion_group" else "cell"
        about = request.about
        with self._lock:  # one generator per question; the two questions may come from two threads
            rng = self._rngs[question]
            draw = lambda: float(rng.random())  # noqa: E731 - the failure functions take a draw()
            correct = draw() < self.accuracy
            if question == "group":
                return self._group(about, correct, draw)
            return self._cell(about, correct, draw)

    def _failure(self, draw: vlm_failures.Draw) -> str:
        if self.failures == "mixed":
            return "wrong" if draw() < 0.5 else "garbage"
        return self.failures

    def _count(self, kind: str) -> None:
        self.wrong_answers[kind] = self.wrong_answers.get(kind, 0) + 1

    def _group(self, about: dict[str, Any], correct: bool, draw: vlm_failures.Draw) -> str:
        scene = about["scene"]
        members = sorted(self.truth.companion_tracks(tuple(scene.tracks)))
        if correct:
            return vlm_failures.group_json(members, "simulated VLM: the people who walk with the robot (ground truth)")
        failure = self._failure(draw)
        self._count(failure)
        if failure == "garbage":
            return vlm_failures.garbage_text("mixed", draw)
        wrong = vlm_failures.wrong_members(members, scene, "mixed", draw)
        return vlm_failures.group_json(wrong, "simulated VLM: a wrong group")

    def _cell(self, about: dict[str, Any], correct: bool, draw: vlm_failures.Draw) -> str:
        scene, group, space, previous = about["scene"], about["group"], about["space"], about.get("previous")
        answer = self._cells.select_cell(scene, group, space, previous)
        if answer.ok and answer.cell is not None:
            row, col = answer.cell.row, answer.cell.col
        else:  # no safe cell: a model still names one, and the validator refuses it
            row, col = 1, 1
        if correct:
            return vlm_failures.cell_json(row, col, "simulated VLM: the cell beside the group (ground truth)")
        failure = self._failure(draw)
        self._count(failure)
        if failure == "garbage":
            return vlm_failures.garbage_text("mixed", draw)
        row, col = vlm_failures.wrong_cell(row, col, space, "mixed", draw)
        return vlm_failures.cell_json(row, col, "simulated VLM: a wrong cell")


class SimulatedReasonerBackend(ReasonerBackend):
    """Sim only: a VLM with the paper's accuracy and latency, answering from the ground truth."""

    Options = SimulatedOptions
    inline = True  # a millisecond a call and deterministic; its latency is modelled in sim time
    needs_truth = True

    def default_latency(self, options: SimulatedOptions) -> Any:
        return preset_latency(options.preset)

    def build(self, options: Any, profile: ProfileInfo) -> Any:
        raise ConfigError(f"config reasoners.{profile.name}: backend 'simulated' answers from the simulator's "
                          "ground truth, so it runs only in the sim")

    def build_with_truth(self, options: SimulatedOptions, profile: ProfileInfo, truth: Truth) -> VlmReasoner:
        seed = int(getattr(profile, "seed", 0))
        label = options.preset or f"accuracy {options.resolved_accuracy():g}"
        client = SimulatedClient(truth, options, seed, name=f"simulated {label}")
        return VlmReasoner(client, name=f"{profile.name}({client.name})")


__all__ = ["FAILURES", "PAPER_ACCURACY", "PRESETS", "SimulatedClient", "SimulatedOptions",
           "SimulatedReasonerBackend", "Truth", "preset_latency"]
