"""The CBF as a cost: ``w_cbf max(0, (1 - gamma) h_i(x_t) - h_i(x_{t+1}))`` per person and step.

``h_i(p) = |p - p_i|^2 - r^2`` with each person predicted at constant velocity over the
horizon (not frozen); cbf.py has the barrier and the shield that enforces the condition
exactly on the first command.

Batch form, with h' = h + r^2 (the squared distance): ``relu((1-g) h - h_next) = relu(c - z)``
with ``z = h'_next - (1-g) h'`` and ``c = g r^2``, and ``sum relu(c - z) = c N - sum min(z, c)``:
three passes fewer over the (K, P, T) block than the literal form.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
import torch

from bt_companion.control.costs.base import CostContext, CostTerm, Rollout, Scalars, Workspace

if TYPE_CHECKING:
    from bt_companion.control.mppi_config import MPPIConfig

# The fused path pads people to a multiple of this with far-away dummies, so a person
# stepping into range does not change the compiled graph's shapes (no recompiling).
PEOPLE_BUCKET = 4
FAR_AWAY_M = 1.0e3  # a dummy person this far contributes exactly zero CBF cost


class CBFCost(CostTerm):
    """``weight`` is w_cbf; ``gamma`` and ``radius`` are the barrier's (the shield uses the same)."""

    name = "cbf"
    safety = True
    SCALARS = ("w",)

    def __init__(self, weight: float = 2000.0, gamma: float = 0.2, radius: float = 1.0, enabled: bool = True) -> None:
        super().__init__(weight, enabled)
        self.gamma, self.radius = float(gamma), float(radius)

    @classmethod
    def from_config(cls, config: MPPIConfig) -> CBFCost:
        return cls(config.w_cbf, config.cbf_gamma, config.person_radius)

    def applies(self, ctx: CostContext) -> bool:
        return ctx.people is not None

    def add_batch(self, ctx: CostContext, ws: Workspace, out: torch.Tensor) -> None:
        people = ctx.people
        assert people is not None
        k, t = ws.x.shape
        p = people.px.shape[0]
        h, d, q = (ws.scratch(f"cbf_{n}", (k, p, t)) for n in "hdq")
        torch.sub(ws.x.unsqueeze(1), people.px.unsqueeze(0), out=h)
        h.square_()
        torch.sub(ws.y.unsqueeze(1), people.py.unsqueeze(0), out=q)
        h.addcmul_(q, q)
        g = 1.0 - self.gamma
        torch.sub(h[:, :, 1:], h[:, :, :-1], alpha=g, out=d[:, :, 1:])
        torch.sub(h[:, :, 0], people.d0.unsqueeze(0), alpha=g, out=d[:, :, 0])
        c = self.gamma * self.radius**2
        d.clamp_(max=c)
        viol = d.view(k, -1).sum(dim=1).mul_(-1.0).add_(c * p * t)
        out.add_(viol.clamp_(min=0.0), alpha=self.weight)

    def scalars(self, ctx: CostContext) -> dict[str, float]:
        return {"w": self.weight}

    def tensors(self, ctx: CostContext) -> dict[str, torch.Tensor]:
        """People padded to a multiple of PEOPLE_BUCKET (at least one bucket) with far-away dummies."""
        f32, dev, t = torch.float32, ctx.device, ctx.horizon
        if ctx.people is not None:
            px, py, d0 = ctx.people.px, ctx.people.py, ctx.people.d0
        else:
            px = py = torch.zeros((0, t), dtype=f32, device=dev)
            d0 = torch.zeros((0,), dtype=f32, device=dev)
        n = px.shape[0]
        pad = (-n) % PEOPLE_BUCKET or (PEOPLE_BUCKET if n == 0 else 0)
        if pad:
            # dummies far from the robot (not from the odom origin, where it may be)
            far = torch.full((pad, t), FAR_AWAY_M, dtype=f32, device=dev)
            px = torch.cat([px, far + ctx.pose0[0]])
            py = torch.cat([py, far + ctx.pose0[1]])
            d0 = torch.cat([d0, torch.full((pad,), 2 * FAR_AWAY_M**2, dtype=f32, device=dev)])
        return {"px": px, "py": py, "d0": d0}

    def pure(self, r: Rollout, s: Scalars, t: Mapping[str, torch.Tensor]) -> torch.Tensor:
        px, py, d0 = t["px"], t["py"], t["d0"]
        h = (r.x.unsqueeze(1) - px.unsqueeze(0)) ** 2 + (r.y.unsqueeze(1) - py.unsqueeze(0)) ** 2
        h_prev = torch.cat([d0.view(1, -1, 1).expand(h.shape[0], -1, 1), h[:, :, :-1]], dim=2)
        g, rr = self.gamma, self.radius * self.radius
        viol = torch.clamp((1.0 - g) * h_prev - h + g * rr, min=0.0)
        return s["w"] * viol.sum(dim=(1, 2))

    def one(self, ctx: CostContext, poses: np.ndarray, accel: np.ndarray) -> float:
        if not len(ctx.pred):
            return 0.0
        xy = np.vstack([np.asarray(ctx.pose0[:2])[None, :], poses[:, :2]])  # (T+1, 2)
        d = xy[None, :, :] - ctx.pred  # (P, T+1, 2)
        h = np.einsum("ptk,ptk->pt", d, d) - self.radius**2
        viol = (1.0 - self.gamma) * h[:, :-1] - h[:, 1:]
        return self.weight * float(np.sum(np.maximum(viol, 0.0)))
