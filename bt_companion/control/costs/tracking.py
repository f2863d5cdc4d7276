"""Tracking: ``w_x e_x^2 + w_y e_y^2`` per step (paper eq. 6), errors in the goal's frame.

With ``frame="goal"`` and a goal yaw, x runs along the group's heading (what the cell was
chosen in); otherwise (``"odom"``, or no yaw) the errors are odom's, as in the paper.
Both are one quadratic form in the odom errors:
``w_x (c ex + s ey)^2 + w_y (-s ex + c ey)^2 = ex (qa ex + qc ey) + qb ey^2``.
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


class TrackingCost(CostTerm):
    """Goal-frame quadratic tracking; ``weight`` scales both axis weights."""

    name = "tracking"
    SCALARS = ("xd", "yd", "qa", "qb", "qc")

    def __init__(self, w_x: float = 50.0, w_y: float = 10.0, frame: str = "goal", weight: float = 1.0,
                 enabled: bool = True) -> None:
        super().__init__(weight, enabled)
        if frame not in ("goal", "odom"):
            raise ValueError(f"TrackingCost.frame must be 'goal' or 'odom', got {frame!r}")
        self.w_x, self.w_y, self.frame = float(w_x), float(w_y), frame

    @classmethod
    def from_config(cls, config: MPPIConfig) -> TrackingCost:
        return cls(config.w_x, config.w_y, config.tracking_frame)

    def quad(self, goal_yaw: float | None) -> tuple[float, float, float]:
        """(qa, qb, qc) of the quadratic form in odom errors, weight included."""
        if self.frame == "goal" and goal_yaw is not None:
            cg, sg = math.cos(goal_yaw), math.sin(goal_yaw)
        else:
            cg, sg = 1.0, 0.0
        wx, wy = self.weight * self.w_x, self.weight * self.w_y
        return wx * cg * cg + wy * sg * sg, wx * sg * sg + wy * cg * cg, 2.0 * (wx - wy) * cg * sg

    def add_batch(self, ctx: CostContext, ws: Workspace, out: torch.Tensor) -> None:
        xd, yd = ctx.goal_xy
        qa, qb, qc = self.quad(ctx.goal_yaw)
        ex, ey, acc = ws.tmp, ws.tmp2, ws.c
        torch.sub(ws.x, xd, out=ex)
        torch.sub(ws.y, yd, out=ey)
        torch.mul(ey, qc, out=acc)
        acc.add_(ex, alpha=qa).mul_(ex)
        acc.addcmul_(ey, ey, value=qb)
        torch.sum(acc, dim=1, out=ws.row)
        out.add_(ws.row)

    def scalars(self, ctx: CostContext) -> dict[str, float]:
        qa, qb, qc = self.quad(ctx.goal_yaw)
        return {"xd": ctx.goal_xy[0], "yd": ctx.goal_xy[1], "qa": qa, "qb": qb, "qc": qc}

    def pure(self, r: Rollout, s: Scalars, t: Mapping[str, torch.Tensor]) -> torch.Tensor:
        ex, ey = r.x - s["xd"], r.y - s["yd"]
        return (ex * (s["qa"] * ex + s["qc"] * ey) + s["qb"] * ey * ey).sum(dim=1)

    def one(self, ctx: CostContext, poses: np.ndarray, accel: np.ndarray) -> float:
        qa, qb, qc = self.quad(ctx.goal_yaw)
        ex, ey = poses[:, 0] - ctx.goal_xy[0], poses[:, 1] - ctx.goal_xy[1]
        return float(np.sum(ex * (qa * ex + qc * ey) + qb * ey * ey))
