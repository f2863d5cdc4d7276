"""Smoothness and MPPI's control cost: ``sum_t a_t (w_acc a_t + lambda Sigma^-1 U_t)``.

``w_acc a^2`` penalises the acceleration, which is the action rate of the velocity
command (the smoothness cost). ``lambda U^T Sigma^-1 eps`` is MPPI's own control term, as
pytorch_mppi computes it; with ``eps = a - U`` it is ``lambda U Sigma^-1 a`` minus the
per-call constant ``lambda U Sigma^-1 U``, the same for every sample (it cancels in the
weights), so the sums leave it out and ``offset`` has it (the benchmark checks the two
implementations agree on identical samples).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
import torch

from bt_companion.control.costs.base import CostContext, CostTerm, Rollout, Scalars, Workspace

if TYPE_CHECKING:
    from bt_companion.control.mppi_config import MPPIConfig


class ControlCost(CostTerm):
    """``weight`` scales the smoothness weights ``w_acc`` (not MPPI's control term)."""

    name = "control"

    def __init__(self, w_acc: Sequence[float] = (0.5, 0.5, 0.2), temperature: float = 5.0,
                 noise_sigma: Sequence[float] = (1.5, 1.5, 2.0), weight: float = 1.0, enabled: bool = True) -> None:
        super().__init__(weight, enabled)
        self.w_acc = tuple(float(w) for w in w_acc)
        self.temperature = float(temperature)
        self.noise_sigma = tuple(float(s) for s in noise_sigma)
        self.bind(torch.device("cpu"))

    @classmethod
    def from_config(cls, config: MPPIConfig) -> ControlCost:
        return cls(config.w_acc, config.temperature, config.noise_sigma)

    @property
    def active(self) -> bool:
        return self.enabled  # weight 0 drops the smoothness, not MPPI's control term

    def bind(self, device: torch.device) -> None:
        f32 = torch.float32
        w = torch.tensor(self.w_acc, dtype=torch.float64) * self.weight
        self._w_np = w.numpy()
        self._scale_np = self.temperature / np.asarray(self.noise_sigma, dtype=float) ** 2  # lambda Sigma^-1
        self._w_acc = w.to(f32).view(3, 1, 1).to(device)
        self._scale = torch.tensor(self._scale_np, dtype=f32).view(3, 1).to(device)

    def add_batch(self, ctx: CostContext, ws: Workspace, out: torch.Tensor) -> None:
        a, tmp3 = ws.a, ws.tmp3
        us = (ctx.u * self._scale).unsqueeze(1)
        torch.addcmul(us, a, self._w_acc, out=tmp3)
        tmp3.mul_(a)
        out.add_(tmp3[0].sum(dim=1)).add_(tmp3[1].sum(dim=1)).add_(tmp3[2].sum(dim=1))

    def tensors(self, ctx: CostContext) -> dict[str, torch.Tensor]:
        return {"u": ctx.u, "w_acc": self._w_acc, "scale": self._scale}

    def pure(self, r: Rollout, s: Scalars, t: Mapping[str, torch.Tensor]) -> torch.Tensor:
        a = r.a
        return (a * (t["w_acc"] * a + (t["u"] * t["scale"]).unsqueeze(1))).sum(dim=(0, 2))

    def one(self, ctx: CostContext, poses: np.ndarray, accel: np.ndarray) -> float:
        u = ctx.u.double().cpu().numpy()
        return float(np.sum(accel * (self._w_np[:, None] * accel + self._scale_np[:, None] * u)))

    def offset(self, ctx: CostContext) -> torch.Tensor:
        return -(ctx.u * ctx.u * self._scale).sum()
