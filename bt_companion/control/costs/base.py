"""The cost-term protocol, the typed per-call context, the work space and the registry.

A cost term is one small class (in the manner of Nav2's MPPI critics) that knows one
part of the objective in three forms:

* ``add_batch``: the eager form over the whole (K, T) batch, adding one cost per sample
  into a (K,) tensor, with in-place ops into the controller's preallocated ``Workspace``
  (the fast eager style);
* ``pure``: the same maths as a pure function of the rollout, for ``fused.py`` and
  ``torch.compile``. Per-call numbers arrive as named 0-dim tensors (``SCALARS`` declares
  their names, ``scalars(ctx)`` gives their values), per-call tensors via ``tensors(ctx)``,
  so a moving goal never recompiles;
* ``one``: the cost of one trajectory in float64 numpy (the controller checks the MPPI
  average against the best sample with the safety terms' form).

``safety`` marks the terms whose sum decides whether the weighted average is replaced by
the best sample (obstacles and the CBF). ``offset`` is the per-call constant a term
leaves out of its per-sample sums (it cancels in the MPPI weights); the controller adds
the offsets back to the reported cost.

Registering a term (``register_cost_term``) makes every controller built afterwards sum
it, built from the config with ``from_config``. A term that only defines ``pure`` and
``one`` gets an eager form for free: the default ``add_batch`` evaluates ``pure``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar, NamedTuple

import numpy as np
import torch

from bt_companion.control.costmap import LocalCostmap

if TYPE_CHECKING:
    from bt_companion.control.mppi_config import MPPIConfig


class Rollout(NamedTuple):
    """The sampled batch as the pure forms see it (read-only)."""

    a: torch.Tensor  # (3, K, T) accelerations
    v: torch.Tensor  # (3, K, T) velocities applied during each step
    x: torch.Tensor  # (K, T) pose after each step
    y: torch.Tensor
    yaw: torch.Tensor


@dataclass(frozen=True)
class PeopleForecast:
    """The people the CBF considers, on the device: positions after each step of the horizon."""

    px: torch.Tensor  # (P, T)
    py: torch.Tensor  # (P, T)
    d0: torch.Tensor  # (P,) squared distance from the robot now


@dataclass(frozen=True)
class GridRef:
    """The costmap's obstacle indicator on the device: flat, zero-bordered (see ``padded_indicator``)."""

    flat: torch.Tensor  # ((nx + 2) * (ny + 2),) float32, 1 where the value >= tau
    origin_x: float
    origin_y: float
    resolution: float
    nx: int
    ny: int


@dataclass(frozen=True)
class CostContext:
    """What the cost terms need for one ``command()`` call, built once per call."""

    pose0: tuple[float, float, float]  # the robot now (odom x, y, yaw)
    goal_xy: tuple[float, float]
    goal_yaw: float | None
    u: torch.Tensor  # (3, T) the nominal sequence the samples are drawn around
    pred: np.ndarray  # (P, T+1, 2) float64 people forecast, row 0 = now
    people: PeopleForecast | None  # the same on the device; None with nobody near
    costmap: LocalCostmap | None
    grid: GridRef | None  # None when no cell of the costmap is an obstacle
    tau: float  # costmap value from which a cell is an obstacle
    dt: float
    horizon: int
    device: torch.device
    goal_v: tuple[float, float] = (0.0, 0.0)  # how the goal moves (odom m/s): the reference over the horizon


@dataclass
class Workspace:
    """The controller's preallocated (K, T) buffers.

    ``a``, ``v``, ``x``, ``y``, ``yaw`` hold the batch and must not be written by a term;
    ``c``, ``s``, ``tmp``, ``tmp2`` (K, T), ``tmp3`` (3, K, T) and ``row`` (K,) are scratch,
    free for any term (the rollout is done with them by then).
    """

    a: torch.Tensor
    v: torch.Tensor
    x: torch.Tensor
    y: torch.Tensor
    yaw: torch.Tensor
    c: torch.Tensor
    s: torch.Tensor
    tmp: torch.Tensor
    tmp2: torch.Tensor
    tmp3: torch.Tensor
    row: torch.Tensor
    cost: torch.Tensor  # (K,) total
    safety: torch.Tensor  # (K,) the safety terms' part of it
    w: torch.Tensor  # (K,) MPPI weights
    _extra: dict[str, torch.Tensor] = field(default_factory=dict)

    @classmethod
    def allocate(cls, k: int, t: int, device: torch.device) -> Workspace:
        f32 = torch.float32

        def kt() -> torch.Tensor:
            return torch.empty((k, t), dtype=f32, device=device)

        def k3() -> torch.Tensor:
            return torch.empty((3, k, t), dtype=f32, device=device)

        def kk() -> torch.Tensor:
            return torch.empty((k,), dtype=f32, device=device)

        return cls(a=k3(), v=k3(), x=kt(), y=kt(), yaw=kt(), c=kt(), s=kt(), tmp=kt(), tmp2=kt(),
                   tmp3=k3(), row=kk(), cost=kk(), safety=kk(), w=kk())

    def rollout_buffers(self) -> dict[str, torch.Tensor]:
        """The buffers ``motion.rollout`` writes into."""
        return {"v": self.v, "x": self.x, "y": self.y, "yaw": self.yaw, "c": self.c, "s": self.s, "tmp": self.tmp}

    def batch(self) -> Rollout:
        return Rollout(self.a, self.v, self.x, self.y, self.yaw)

    def scratch(self, name: str, shape: tuple[int, ...]) -> torch.Tensor:
        """A named buffer of ``shape`` kept between calls, regrown when a bigger one is asked for."""
        n = 1
        for d in shape:
            n *= d
        buf = self._extra.get(name)
        if buf is None or buf.numel() < n:
            buf = torch.empty((n,), dtype=torch.float32, device=self.x.device)
            self._extra[name] = buf
        return buf[:n].view(shape)


Scalars = Mapping[str, "torch.Tensor | float"]


class CostTerm:
    """One term of the MPPI objective; subclass, set ``name``, and define ``pure`` and ``one``.

    ``weight`` scales the term (what it multiplies is the subclass's to say), ``enabled``
    switches it off without unregistering it; a term with weight 0 is skipped too.
    """

    name: ClassVar[str] = ""
    safety: ClassVar[bool] = False  # counts towards the "safety" score (obstacles, CBF)
    SCALARS: ClassVar[tuple[str, ...]] = ()  # names of the per-call numbers ``pure`` reads

    def __init__(self, weight: float = 1.0, enabled: bool = True) -> None:
        self.weight = float(weight)
        self.enabled = bool(enabled)

    @classmethod
    def from_config(cls, config: MPPIConfig) -> CostTerm:
        """The term as the controller builds it from its config (default: the term's own defaults)."""
        return cls()

    def bind(self, device: torch.device) -> None:
        """Called once by the controller: move constant tensors to its device."""

    @property
    def active(self) -> bool:
        """Summed at all by this controller (fixed for its lifetime: the fused graph depends on it)."""
        return self.enabled and self.weight != 0.0

    def applies(self, ctx: CostContext) -> bool:
        """Whether the term can be non-zero this call (e.g. the facing cost needs a goal yaw)."""
        return True

    # -- the three forms -------------------------------------------------------------
    def add_batch(self, ctx: CostContext, ws: Workspace, out: torch.Tensor) -> None:
        """Add this term's cost of every sample into ``out`` (K,); default: evaluate ``pure``."""
        out.add_(self.pure(ws.batch(), self.scalars(ctx), self.tensors(ctx)))

    def pure(self, r: Rollout, s: Scalars, t: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """(K,) cost per sample as a pure function (no in-place ops): the fused/compiled form."""
        raise NotImplementedError(f"cost term {self.name!r} has no pure form")

    def one(self, ctx: CostContext, poses: np.ndarray, accel: np.ndarray) -> float:
        """The cost of one trajectory: (T, 3) poses after each step, (3, T) accelerations."""
        raise NotImplementedError(f"cost term {self.name!r} has no single-trajectory form")

    # -- per-call inputs of the pure form ----------------------------------------------
    def scalars(self, ctx: CostContext) -> dict[str, float]:
        """Values of ``SCALARS`` this call; neutral values (a zero weight) when ``applies`` is False."""
        return {}

    def tensors(self, ctx: CostContext) -> dict[str, torch.Tensor]:
        """Per-call tensors of the pure form; fixed shapes, so the compiled graph is reused."""
        return {}

    def offset(self, ctx: CostContext) -> float | torch.Tensor:
        """The per-call constant left out of every sample's sum (added back to the reported cost)."""
        return 0.0


COST_TERMS: dict[str, type[CostTerm]] = {}


def register_cost_term(cls: type[CostTerm], *, replace: bool = False) -> type[CostTerm]:
    """Add a term class to the registry (usable as a decorator); controllers built later sum it."""
    if not (isinstance(cls, type) and issubclass(cls, CostTerm)):
        raise TypeError(f"a cost term must subclass CostTerm, got {cls!r}")
    if not cls.name:
        raise ValueError(f"cost term class {cls.__name__} has no name")
    if cls.name in COST_TERMS and not replace and COST_TERMS[cls.name] is not cls:
        raise ValueError(f"a cost term named {cls.name!r} is already registered ({COST_TERMS[cls.name].__name__})")
    COST_TERMS[cls.name] = cls
    return cls


def unregister_cost_term(name: str) -> None:
    """Remove a term from the registry (tests; a controller already built keeps its terms)."""
    COST_TERMS.pop(name, None)


def cost_terms_from(config: MPPIConfig) -> list[CostTerm]:
    """One instance of every registered term, built from ``config``, in registration order."""
    return [cls.from_config(config) for cls in COST_TERMS.values()]
