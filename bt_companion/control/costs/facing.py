"""Facing: ``w_yaw (1 - cos(yaw - yaw_d))`` per step when the goal has a yaw.

The base is omnidirectional, so the heading is free: this only keeps the robot looking
where the group walks. The constant ``w_yaw`` per step is the same for every sample (it
cancels in the MPPI weights), so the per-sample sums leave it out and ``offset`` has it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
import torch

from bt_companion.control.costs.base import CostContext, CostTerm, Rollout, Scalars, Workspace

if TYPE_CHECKING:
    from bt_companion.control.mppi_config import MPPIConfig


class FacingCost(CostTerm):
    """``weight`` is w_yaw."""

    name = "facing"
    SCALARS = ("w", "yaw_d")

    def __init__(self, weight: float = 2.0, enabled: bool = True) -> None:
        super().__init__(weight, enabled)

    @classmethod
    def from_config(cls, config: MPPIConfig) -> FacingCost:
        return cls(config.w_yaw)

    def applies(self, ctx: CostContext) -> bool:
        return ctx.goal_yaw is not None

    def add_batch(self, ctx: CostContext, ws: Workspace, out: torch.Tensor) -> None:
        assert ctx.goal_yaw is not None
        torch.sub(ws.yaw, float(ctx.goal_yaw), out=ws.tmp)
        ws.tmp.cos_()
        torch.sum(ws.tmp, dim=1, out=ws.row)
        out.add_(ws.row, alpha=-self.weight)

    def scalars(self, ctx: CostContext) -> dict[str, float]:
        if ctx.goal_yaw is None:
            return {"w": 0.0, "yaw_d": 0.0}
        return {"w": self.weight, "yaw_d": float(ctx.goal_yaw)}

    def pure(self, r: Rollout, s: Scalars, t: Mapping[str, torch.Tensor]) -> torch.Tensor:
        return (-s["w"] * torch.cos(r.yaw - s["yaw_d"])).sum(dim=1)

    def one(self, ctx: CostContext, poses: np.ndarray, accel: np.ndarray) -> float:
        if ctx.goal_yaw is None:
            return 0.0
        return -self.weight * float(np.sum(np.cos(poses[:, 2] - ctx.goal_yaw)))

    def offset(self, ctx: CostContext) -> float:
        return self.weight * ctx.horizon if ctx.goal_yaw is not None and math.isfinite(ctx.goal_yaw) else 0.0
