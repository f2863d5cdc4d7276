"""Tracking: ``w_x e_x^2 + w_y e_y^2`` per step (paper eq. 6), errors in the goal's frame.

The reference moves: after step k (time ``t_k = (k + 1) dt``) the goal is at
``goal + v_goal t_k``, with ``v_goal`` the goal's own velocity (``Goal.vx``/``vy``: a cell
moves with its group). Why: the paper's cost pulls every step toward where the cell is *now*,
so a robot walking with the group settles about ``v / (controller bandwidth)`` behind its
cell (1.1 m at walking speed here), right at the lag limit; tracking the moving reference
removes that steady-state lag. A goal that does not move (``v_goal = 0``) is the paper's cost.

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
    SCALARS = ("xd", "yd", "qa", "qb", "qc", "vx", "vy")

    def __init__(self, w_x: float = 50.0, w_y: float = 10.0, frame: str = "goal", weight: float = 1.0,
                 enabled: bool = True) -> None:
        super().__init__(weight, enabled)
        if frame not in ("goal", "odom"):
            raise ValueError(f"TrackingCost.frame must be 'goal' or 'odom', got {frame!r}")
        self.w_x, self.w_y, self.frame = float(w_x), float(w_y), frame
        self._times: dict[tuple[int, float, str, str], torch.Tensor] = {}

    def step_times(self, ctx: CostContext) -> torch.Tensor:
        """(T,) time after each step, ``(k + 1) dt``, on the device (made once per shape)."""
        key = (ctx.horizon, ctx.dt, str(ctx.device), str(ctx.u.dtype))
        if key not in self._times:
            self._times[key] = torch.arange(1, ctx.horizon + 1, dtype=ctx.u.dtype, device=ctx.device) * ctx.dt
        return self._times[key]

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
        vx, vy = ctx.goal_v
        qa, qb, qc = self.quad(ctx.goal_yaw)
        ex, ey, acc = ws.tmp, ws.tmp2, ws.c
        torch.sub(ws.x, xd, out=ex)
        torch.sub(ws.y, yd, out=ey)
        if vx or vy:  # the reference after each step: goal + v t_k
            tk = self.step_times(ctx)
            ex.sub_(tk * vx)
            ey.sub_(tk * vy)
        torch.mul(ey, qc, out=acc)
        acc.add_(ex, alpha=qa).mul_(ex)
        acc.addcmul_(ey, ey, value=qb)
        torch.sum(acc, dim=1, out=ws.row)
        out.add_(ws.row)

    def scalars(self, ctx: CostContext) -> dict[str, float]:
        qa, qb, qc = self.quad(ctx.goal_yaw)
        return {"xd": ctx.goal_xy[0], "yd": ctx.goal_xy[1], "qa": qa, "qb": qb, "qc": qc,
                "vx": ctx.goal_v[0], "vy": ctx.goal_v[1]}

    def tensors(self, ctx: CostContext) -> dict[str, torch.Tensor]:
        return {"tk": self.step_times(ctx)}

    def pure(self, r: Rollout, s: Scalars, t: Mapping[str, torch.Tensor]) -> torch.Tensor:
        ex, ey = r.x - s["xd"] - s["vx"] * t["tk"], r.y - s["yd"] - s["vy"] * t["tk"]
        return (ex * (s["qa"] * ex + s["qc"] * ey) + s["qb"] * ey * ey).sum(dim=1)

    def one(self, ctx: CostContext, poses: np.ndarray, accel: np.ndarray) -> float:
        qa, qb, qc = self.quad(ctx.goal_yaw)
        tk = (np.arange(len(poses)) + 1.0) * ctx.dt
        ex = poses[:, 0] - ctx.goal_xy[0] - ctx.goal_v[0] * tk
        ey = poses[:, 1] - ctx.goal_xy[1] - ctx.goal_v[1] * tk
        return float(np.sum(ex * (qa * ex + qc * ey) + qb * ey * ey))
