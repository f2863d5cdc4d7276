"""The VLM reasoner: render the picture, fill the prompt, ask a backend, parse strictly.

Every VLM backend (openai, gemini, transformers) only has to turn (system text, user text,
PNGs, JSON schema) into answer text; this module does everything that must be the same for
all of them, so their success rates compare the models, not the glue: the same images
(the one-shot example's picture first, then the real one, each with a caption saying which),
the same prompts, the same schema with ``reasoning`` first (the model writes its chain of
thought before committing to an answer), and the same strict parsing. A failed request
or a rejected answer becomes an answer with ``error`` set, never an exception: the worker
and the skills treat "no usable answer" as one case.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

import numpy as np

from bt_companion.clock import Clock, WallClock
from bt_companion.model import Cell, Group, Scene
from bt_companion.reasoning import prompt_examples, render
from bt_companion.reasoning.backends import ProfileInfo, ReasonerBackend
from bt_companion.reasoning.base import CellAnswer, GroupAnswer
from bt_companion.reasoning.evidence import EvidenceConfig
from bt_companion.reasoning.parse import AnswerRejected, RejectionCounter, parse_cell, parse_group
from bt_companion.reasoning.prompts import cell_values, group_values, load_prompt
from bt_companion.settings import setting

if TYPE_CHECKING:
    from bt_companion.space import InteractionSpace

log = logging.getLogger(__name__)


class TransportError(Exception):
    """A backend request failed (connection, timeout, HTTP status, SDK error).

    Backends raise only this, with a message that never contains a credential.
    """


# What a backend writes before each picture when two are sent, so the model knows which is which.
EXAMPLE_CAPTION = "First image: the Example's picture (marked EXAMPLE; not the real scene)."
REAL_CAPTION = "Second image: the real picture. Answer about this one."


@dataclass(frozen=True)
class VlmRequest:
    """One question for a backend: texts, the pictures as PNG bytes, and the answer schema.

    ``image_png`` is the real picture; ``example_png`` the one-shot example's (empty: none).
    Backends send :meth:`images` in order, each after its caption.
    """

    system: str
    user: str
    image_png: bytes
    schema_name: str
    schema: dict[str, Any]
    #: What the picture shows, as objects (``scene``, ``group``, ``space``, ``previous``): for a
    #: client that answers from the sim's ground truth instead of looking (the ``simulated``
    #: backend); a real backend never reads it.
    about: dict[str, Any] = field(default_factory=dict)
    #: The one-shot example's picture (PNG), sent before the real one; empty for no example image.
    example_png: bytes = b""

    def images(self) -> list[tuple[str, bytes]]:
        """The pictures to send, in order, each with the caption to write before it.

        Example then real, captioned, when there is an example picture; the real picture alone
        (no caption) when not; nothing for a client that does not see images.
        """
        if not self.image_png:
            return []
        if not self.example_png:
            return [("", self.image_png)]
        return [(EXAMPLE_CAPTION, self.example_png), (REAL_CAPTION, self.image_png)]


class VlmBackend(Protocol):
    """The one thing a VLM backend does: answer a request with text (or raise TransportError).

    A client may set ``sees_images = False`` (the simulated VLM): the pictures are then not
    rendered for it, and ``image_png`` and ``example_png`` are empty.
    """

    name: str

    def complete(self, request: VlmRequest) -> str: ...


def group_schema(live_ids: list[int]) -> dict[str, Any]:
    """JSON schema of the group answer; ``reasoning`` first so the model thinks before answering."""
    items: dict[str, Any] = {"type": "integer"}
    if live_ids:
        items["enum"] = sorted(live_ids)
    return {
        "type": "object",
        "properties": {
            "reasoning": {"type": "string"},
            "members": {"type": "array", "items": items},
        },
        "required": ["reasoning", "members"],
        "additionalProperties": False,
    }


def cell_schema(n_rows: int, n_cols: int) -> dict[str, Any]:
    """JSON schema of the cell answer, with the grid's bounds as limits."""
    return {
        "type": "object",
        "properties": {
            "reasoning": {"type": "string"},
            "row": {"type": "integer", "minimum": 1, "maximum": n_rows},
            "col": {"type": "integer", "minimum": 1, "maximum": n_cols},
        },
        "required": ["reasoning", "row", "col"],
        "additionalProperties": False,
    }


class VlmReasoner:
    """A Reasoner that asks a vision-language model through ``backend``.

    It keeps the robot's recent positions from the scenes it is shown, so both pictures
    can draw the robot's own path beside the people's (the paper's cue "who walks with the
    robot"); people's paths come from ``Track.history``, which the tracker (and the sim's
    oracle) fill. ``clock`` times the requests (wall time by default; the sim's latency model
    replaces it in the worker). ``evidence`` is the walking-together rule the group answer is
    held against (``GroupQuestion``); the prompt states its thresholds, so pass the one in
    force when it is not the default.
    """

    def __init__(
        self,
        backend: VlmBackend,
        *,
        name: str | None = None,
        clock: Clock | None = None,
        image_px: int = 768,
        trail_s: float = 4.0,
        evidence: EvidenceConfig | None = None,
    ) -> None:
        self.backend = backend
        self.name = name or backend.name
        self.clock = clock or WallClock()
        self.image_px = image_px
        self.trail_s = trail_s
        self.evidence = evidence or EvidenceConfig()
        self.rejections = RejectionCounter()
        self._robot_trail: deque[tuple[float, float, float]] = deque(maxlen=64)
        self._trail_lock = threading.Lock()  # the group and cell questions run on two threads
        self._group_prompt = load_prompt("identify_group")
        self._cell_prompt = load_prompt("select_cell")
        # (scene t, PNG) of the last interaction-space picture sent: what RViz's reasoner_image shows
        self.last_space_png: tuple[float, bytes] | None = None

    # -- the two questions ------------------------------------------------------------
    def identify_group(self, scene: Scene, previous: Group | None) -> GroupAnswer:
        self._remember_robot(scene)
        ids = sorted(scene.track_ids)
        sees = self._sees_images
        texts = self._group_prompt.render(
            sees, **group_values(scene, previous, trail_s=self.trail_s, evidence=self.evidence)
        )
        png = render.encode_png(render.render_group_image(
            scene, robot_trail=self._trail(scene.t), size_px=self.image_px, trail_s=self.trail_s
        )) if sees else b""
        example = prompt_examples.group_example_png(self.image_px, self.trail_s) if sees else b""
        request = VlmRequest(texts.system, texts.user, png, "companion_group", group_schema(ids),
                             about={"scene": scene, "previous": previous}, example_png=example)
        t0 = self.clock.now()
        try:
            text = self.backend.complete(request)
            parsed = parse_group(text, scene.track_ids, scene.t)
        except (TransportError, AnswerRejected) as exc:
            return GroupAnswer(
                group=None, reasoning="", latency_s=self.clock.now() - t0, backend=self.name, t=scene.t,
                prompt_version=texts.version, error=self._failed("identify_group", exc),
            )
        self.rejections.accept()
        return GroupAnswer(
            group=parsed.group, reasoning=parsed.reasoning, latency_s=self.clock.now() - t0,
            backend=self.name, t=scene.t, prompt_version=texts.version,
        )

    def select_cell(
        self, scene: Scene, group: Group, space: InteractionSpace, previous: Cell | None
    ) -> CellAnswer:
        self._remember_robot(scene)
        sees = self._sees_images
        texts = self._cell_prompt.render(
            sees, **cell_values(scene, group, space, previous, trail_s=self.trail_s)
        )
        png = render.encode_png(render.render_space_image(
            scene, group, space, previous=previous, robot_trail=self._trail(scene.t), trail_s=self.trail_s
        )) if sees else b""
        if png:
            self.last_space_png = (scene.t, png)
        example = prompt_examples.cell_example_png(self.trail_s) if sees else b""
        request = VlmRequest(
            texts.system, texts.user, png, "companion_cell", cell_schema(space.n_rows, space.n_cols),
            about={"scene": scene, "group": group, "space": space, "previous": previous},
            example_png=example,
        )
        t0 = self.clock.now()
        try:
            text = self.backend.complete(request)
            parsed = parse_cell(text, space)
        except (TransportError, AnswerRejected) as exc:
            return CellAnswer(
                cell=None, reasoning="", latency_s=self.clock.now() - t0, backend=self.name, t=scene.t,
                prompt_version=texts.version, error=self._failed("select_cell", exc),
            )
        self.rejections.accept()
        return CellAnswer(
            cell=parsed.cell, reasoning=parsed.reasoning, latency_s=self.clock.now() - t0,
            backend=self.name, t=scene.t, prompt_version=texts.version,
        )

    # -- helpers ------------------------------------------------------------------------
    @property
    def _sees_images(self) -> bool:
        return bool(getattr(self.backend, "sees_images", True))

    def _failed(self, question: str, exc: Exception) -> str:
        if isinstance(exc, AnswerRejected):
            reason, detail = exc.reason, exc.detail
        else:
            reason, detail = "transport", str(exc)
        self.rejections.reject(reason)
        # A dead server fails every request: say so the first time and then every 20th time,
        # so the log stays readable; the counts are in the run's reasoner stats.
        n = self.rejections.counts.get(reason, 0)
        level = logging.WARNING if n == 1 or n % 20 == 0 else logging.DEBUG
        log.log(level, "%s %s: answer not used (%s: %s) [%d so far]", self.name, question, reason, detail, n)
        return f"{reason}: {detail}"

    def _remember_robot(self, scene: Scene) -> None:
        r = scene.robot
        with self._trail_lock:
            if not self._robot_trail or scene.t > self._robot_trail[-1][0]:
                self._robot_trail.append((scene.t, r.x, r.y))

    def _trail(self, t: float) -> np.ndarray:
        with self._trail_lock:
            rows = [p for p in self._robot_trail if t - self.trail_s <= p[0] <= t]
        return np.array(rows, dtype=float).reshape(-1, 3)


# -- the shape of a VLM backend (bt_companion.reasoning.backends) -------------------------------
@dataclass(frozen=True)
class VlmOptions:
    """The options every VLM backend takes besides its client's own."""

    image_px: int = setting(768, "side of the pictures sent to the model (pixels)", minimum=64, maximum=4096)


class VlmReasonerBackend(ReasonerBackend):
    """A backend whose Reasoner is a :class:`VlmReasoner` around a client (:class:`VlmBackend`).

    Subclasses declare ``Options`` (a subclass of :class:`VlmOptions`) and :meth:`client`,
    which makes the client from the options; the SDK is imported there, not at import time.
    """

    Options: ClassVar[type] = VlmOptions

    def client(self, options: Any) -> VlmBackend:
        raise NotImplementedError(f"VLM backend {type(self).__name__} does not define client()")

    @staticmethod
    def client_options(options: Any) -> dict[str, Any]:
        """The options as keyword arguments for the client: all but the :class:`VlmOptions` ones."""
        own = {f.name for f in fields(VlmOptions)}
        return {f.name: getattr(options, f.name) for f in fields(options) if f.name not in own}

    def build(self, options: Any, profile: ProfileInfo) -> VlmReasoner:
        client = self.client(options)
        return VlmReasoner(client, name=f"{profile.name}({client.name})", image_px=options.image_px)
