"""Prompt templates for the two VLM questions, loaded from the package's ``prompts/*.yaml``.

The wording lives in YAML, not in code, so it can be tuned without touching a backend,
and each file carries a ``version`` that is recorded with every answer: a success rate is
only comparable between runs that asked the same question. Templates use
``string.Template`` placeholders (``$N``) because the one-shot example and the answer
format are JSON, whose braces would fight ``str.format``.

A prompt becomes two texts: a system text (role) and a user text (how to read the
picture, the chain-of-thought steps, the one-shot example, then the actual task), which
every backend sends beside the rendered pictures: the one-shot example's own picture first
(``render(True, ...)`` says so in the text), then the real one.

The numbers a prompt states (cell size, clearances, grid bounds, live IDs, answer length) are
placeholders filled by :func:`group_values` and :func:`cell_values` from the live objects the
answer is checked against (the scene, the interaction space and its ``SpaceParams``, the
evidence thresholds, the parser's limits), so the text cannot drift from the validator when
a default changes: the rules the model reads are the rules its answer meets.
"""

from __future__ import annotations

import json
import string
from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from bt_companion.errors import ConfigError
from bt_companion.reasoning.evidence import EvidenceConfig
from bt_companion.reasoning.parse import MAX_ANSWER_CHARS
from bt_companion.space import SpaceParams

if TYPE_CHECKING:
    from bt_companion.model import Cell, Group, Scene
    from bt_companion.reasoning.parse import GridLike

FORMAT = "bt_companion.prompt/1"
PACKAGE = "bt_companion.prompts"

# The placeholders each question may use, and the answer keys its one-shot example must have.
# Every placeholder is filled from a live object (see group_values / cell_values), never typed in.
_QUESTIONS: dict[str, dict[str, tuple[str, ...]]] = {
    "identify_group": {
        "placeholders": ("n_people", "ids", "previous", "t", "trail_s", "together_m", "speed_diff_mps",
                         "max_chars"),
        "answer": ("reasoning", "members"),
    },
    "select_cell": {
        "placeholders": ("N", "M", "members", "previous", "t", "trail_s", "cell_m", "person_clearance_m",
                         "person_clearance_cells", "obstacle_clearance_m", "obstacle_clearance_cells",
                         "max_chars"),
        "answer": ("reasoning", "row", "col"),
    },
}
_KEYS = ("format", "question", "version", "system", "picture", "steps", "example", "task")
_EXAMPLE_KEYS = ("picture", "previous", "answer")


@dataclass(frozen=True)
class PromptTexts:
    """What a backend sends: a system text, a user text, and the prompt's version tag."""

    system: str
    user: str
    version: str


@dataclass(frozen=True)
class PromptTemplate:
    """One question's prompt, checked at load time so a typo fails before any request."""

    question: str
    version: int
    system: str
    picture: str
    steps: tuple[str, ...]
    example_picture: str
    example_previous: str
    example_answer: dict[str, Any]
    task: str
    source: str

    @property
    def version_tag(self) -> str:
        """``identify_group@3``: what answers record as ``prompt_version``."""
        return f"{self.question}@{self.version}"

    def render(self, example_image: bool = False, /, **values: Any) -> PromptTexts:
        """Fill the placeholders and assemble system and user texts.

        Every declared placeholder must be given: a missing value would silently send
        ``$N`` to the model, so it is an error here. ``example_image``: the example's picture
        is sent as the first image and the real one as the second, and the text says which
        is which (a model shown two grids must not answer about the example's). It is
        positional-only so that ``render(**values)`` can never bind it from a values mapping.
        """
        allowed = _QUESTIONS[self.question]["placeholders"]
        missing = [k for k in allowed if k not in values]
        extra = [k for k in values if k not in allowed]
        if missing or extra:
            raise ValueError(
                f"prompt {self.version_tag}: missing values {missing}, unknown values {extra}"
            )
        vals = {k: str(v) for k, v in values.items()}

        def fill(text: str) -> str:
            return string.Template(text).substitute(vals)

        steps = "\n".join(f"Step {i}. {fill(s)}" for i, s in enumerate(self.steps, 1))
        if example_image:
            head = ("Example. Its picture is the FIRST image (an example scene with its own IDs and grid; "
                    "do not answer about it).")
            task_head = "The SECOND image is the real picture: answer about it only.\n"
        else:
            head, task_head = "Example.", ""
        example = (
            f"{head}\n"
            f"Picture: {self.example_picture.strip()}\n"
            f"Previous: {self.example_previous}\n"
            f"Answer: {json.dumps(self.example_answer)}"
        )
        user = "\n\n".join(
            [
                "How to read the picture: " + fill(self.picture).strip(),
                "Reason in these steps:\n" + steps,
                example,
                task_head + fill(self.task).strip(),
            ]
        )
        return PromptTexts(system=fill(self.system).strip(), user=user, version=self.version_tag)


def _placeholders(text: str) -> set[str]:
    names: set[str] = set()
    for match in string.Template.pattern.finditer(text):
        if match.group("invalid") is not None:
            raise ValueError(f"invalid '$' at position {match.start('invalid')}: write '$$' for a dollar sign")
        name = match.group("named") or match.group("braced")
        if name:
            names.add(name)
    return names


def parse_prompt(data: Any, source: str) -> PromptTemplate:
    """Check one prompt file's content and build its template; ConfigError names the problem."""

    def fail(msg: str) -> ConfigError:
        return ConfigError(f"{source}: {msg}")

    if not isinstance(data, dict):
        raise fail("a prompt file must be a mapping")
    unknown = [k for k in data if k not in _KEYS]
    missing = [k for k in _KEYS if k not in data]
    if unknown or missing:
        raise fail(f"unknown keys {unknown}, missing keys {missing}")
    if data["format"] != FORMAT:
        raise fail(f"format must be '{FORMAT}', got {data['format']!r}")
    question = data["question"]
    if question not in _QUESTIONS:
        raise fail(f"question must be one of {sorted(_QUESTIONS)}, got {question!r}")
    version = data["version"]
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise fail(f"version must be a positive integer, got {version!r}")
    for key in ("system", "picture", "task"):
        if not isinstance(data[key], str) or not data[key].strip():
            raise fail(f"'{key}' must be a non-empty string")
    steps = data["steps"]
    if not isinstance(steps, list) or not steps or not all(isinstance(s, str) and s.strip() for s in steps):
        raise fail("'steps' must be a non-empty list of strings")
    example = data["example"]
    if not isinstance(example, dict) or sorted(example) != sorted(_EXAMPLE_KEYS):
        raise fail(f"'example' must have exactly the keys {list(_EXAMPLE_KEYS)}")
    answer = example["answer"]
    want = _QUESTIONS[question]["answer"]
    if not isinstance(answer, dict) or list(answer) != list(want):
        raise fail(f"example answer must have the keys {list(want)} in that order (reasoning first)")
    allowed = set(_QUESTIONS[question]["placeholders"])
    for key in ("system", "picture", "task"):
        try:
            used = _placeholders(data[key])
        except ValueError as exc:
            raise fail(f"'{key}': {exc}") from None
        if used - allowed:
            raise fail(f"'{key}' uses unknown placeholders {sorted(used - allowed)}; allowed: {sorted(allowed)}")
    for i, step in enumerate(steps, 1):
        used = _placeholders(step)
        if used - allowed:
            raise fail(f"step {i} uses unknown placeholders {sorted(used - allowed)}; allowed: {sorted(allowed)}")
    return PromptTemplate(
        question=question,
        version=version,
        system=data["system"],
        picture=data["picture"],
        steps=tuple(steps),
        example_picture=str(example["picture"]),
        example_previous=str(example["previous"]),
        example_answer=dict(answer),
        task=data["task"],
        source=source,
    )


@cache
def load_prompt(question: str) -> PromptTemplate:
    """The installed prompt for ``question`` (``identify_group`` or ``select_cell``).

    Read through importlib.resources so it works from a checkout, a wheel and colcon's
    install alike; cached because the text never changes during a run.
    """
    if question not in _QUESTIONS:
        raise ConfigError(f"unknown prompt question {question!r}; known: {sorted(_QUESTIONS)}")
    name = f"{question}.yaml"
    ref = resources.files(PACKAGE).joinpath(name)
    try:
        text = ref.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"prompt file {name} is missing from package {PACKAGE}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{PACKAGE}/{name}: not valid YAML: {exc}") from None
    template = parse_prompt(data, f"{PACKAGE}/{name}")
    if template.question != question:
        raise ConfigError(f"{PACKAGE}/{name}: declares question {template.question!r}, expected {question!r}")
    return template


def format_ids(ids: Any) -> str:
    """IDs as the prompts write them: ``1, 2, 5``, or ``none``."""
    ids = sorted(int(i) for i in ids)
    return ", ".join(str(i) for i in ids) if ids else "none"


def format_number(x: float) -> str:
    """A number as the prompts and pictures write it: ``0.5``, ``1``, ``1.2`` (no trailing zeros)."""
    return f"{round(float(x), 2):g}"


def group_values(scene: Scene, previous: Group | None, *, trail_s: float,
                 evidence: EvidenceConfig | None = None) -> dict[str, str]:
    """The identify_group placeholders for ``scene``: its live IDs, the previous group, and the
    thresholds the answer is held against (``evidence``: who walks together; the parser's
    longest answer)."""
    ev = evidence or EvidenceConfig()
    ids = sorted(scene.track_ids)
    return {
        "n_people": str(len(ids)),
        "ids": format_ids(ids),
        "previous": format_ids(previous.members) if previous else "none (first question)",
        "t": f"{scene.t:.1f}",
        "trail_s": format_number(trail_s),
        "together_m": format_number(ev.together_m),
        "speed_diff_mps": format_number(ev.speed_diff_mps),
        "max_chars": str(MAX_ANSWER_CHARS),
    }


def cell_values(scene: Scene, group: Group, space: GridLike, previous: Cell | None, *,
                trail_s: float) -> dict[str, str]:
    """The select_cell placeholders for ``space``: its shape, its cell size and the clearances
    its ``unsafe`` cells were computed with (metres and cells), so the prompt states the rule
    ``check_cell`` applies.

    A grid that carries no ``SpaceParams`` (a test's stand-in) is described with the defaults,
    and its cell size is measured from its cell centres.
    """
    params = getattr(space, "params", None)
    if not isinstance(params, SpaceParams):
        params = SpaceParams()
        if space.n_cols >= 2:
            cell_m = float(np.linalg.norm(space.cell(1, 2).position - space.cell(1, 1).position))
        else:
            cell_m = params.delta_m
    else:
        cell_m = params.delta_m
    return {
        "N": str(space.n_cols),
        "M": str(space.n_rows),
        "members": format_ids(group.members),
        "previous": f"row {previous.row}, column {previous.col}" if previous else "none (first question)",
        "t": f"{scene.t:.1f}",
        "trail_s": format_number(trail_s),
        "cell_m": format_number(cell_m),
        "person_clearance_m": format_number(params.person_clearance_m),
        "person_clearance_cells": format_number(params.person_clearance_m / cell_m),
        "obstacle_clearance_m": format_number(params.obstacle_clearance_m),
        "obstacle_clearance_cells": format_number(params.obstacle_clearance_m / cell_m),
        "max_chars": str(MAX_ANSWER_CHARS),
    }
