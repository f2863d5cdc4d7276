"""Obstacles: ``w_o`` for every step whose position is an obstacle cell (paper eq. 7).

An obstacle cell is one whose costmap value is >= tau (c_collision = 1). The batch form is
one gather in the zero-bordered indicator grid (``LocalCostmap.padded_indicator``):
indices are clamped into the padded grid, so every position outside the window lands on
the zero border, with no masks.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
import torch

from bt_companion.control.costs.base import CostContext, CostTerm, Rollout, Scalars, Workspace

if TYPE_CHECKING:
    from bt_companion.control.mppi_config import MPPIConfig

# the fused path's stand-in grid when there is no costmap: a fixed shape, so no recompiling
_EMPTY_GRID_CELLS = 100


class ObstacleCost(CostTerm):
    """``weight`` is w_o."""

    name = "obstacle"
    safety = True
    SCALARS = ("w", "inv", "offx", "offy", "nyp")

    def __init__(self, weight: float = 10000.0, enabled: bool = True) -> None:
        super().__init__(weight, enabled)
        self._zero_grid: torch.Tensor | None = None

    @classmethod
    def from_config(cls, config: MPPIConfig) -> ObstacleCost:
        return cls(config.w_o)

    def applies(self, ctx: CostContext) -> bool:
        return ctx.grid is not None

    def add_batch(self, ctx: CostContext, ws: Workspace, out: torch.Tensor) -> None:
        g = ctx.grid
        assert g is not None
        inv = 1.0 / g.resolution
        ix, iy = ws.tmp, ws.tmp2
        torch.mul(ws.x, inv, out=ix)
        ix.add_(1.0 - g.origin_x * inv).floor_().clamp_(0, g.nx + 1)
        torch.mul(ws.y, inv, out=iy)
        iy.add_(1.0 - g.origin_y * inv).floor_().clamp_(0, g.ny + 1)
        iy.add_(ix, alpha=g.ny + 2)
        # index_select on a flat grid is ~8x faster than torch.take on the CPU
        hits = g.flat.index_select(0, iy.view(-1).long()).view(ws.x.shape)
        torch.sum(hits, dim=1, out=ws.row)
        out.add_(ws.row, alpha=self.weight)

    def scalars(self, ctx: CostContext) -> dict[str, float]:
        g = ctx.grid
        if g is None:
            return {"w": 0.0, "inv": 1.0, "offx": 0.0, "offy": 0.0, "nyp": float(_EMPTY_GRID_CELLS + 2)}
        inv = 1.0 / g.resolution
        return {"w": self.weight, "inv": inv, "offx": 1.0 - g.origin_x * inv, "offy": 1.0 - g.origin_y * inv,
                "nyp": float(g.ny + 2)}

    def tensors(self, ctx: CostContext) -> dict[str, torch.Tensor]:
        if ctx.grid is not None:
            return {"grid": ctx.grid.flat}
        if self._zero_grid is None or self._zero_grid.device != ctx.device:
            n = (_EMPTY_GRID_CELLS + 2) ** 2
            self._zero_grid = torch.zeros((n,), dtype=torch.float32, device=ctx.device)
        return {"grid": self._zero_grid}

    def pure(self, r: Rollout, s: Scalars, t: Mapping[str, torch.Tensor]) -> torch.Tensor:
        grid, nyp = t["grid"], torch.as_tensor(s["nyp"])
        n_rows = grid.numel() // nyp.long()
        # minimum/clamp_min, not clamp(x, 0, tensor): that form reads the bound back (a graph break)
        ix = torch.minimum(torch.floor(r.x * s["inv"] + s["offx"]).clamp_min(0.0), n_rows - 1)
        iy = torch.minimum(torch.floor(r.y * s["inv"] + s["offy"]).clamp_min(0.0), nyp - 1)
        return grid[(ix * nyp + iy).long()].sum(dim=1) * s["w"]

    def one(self, ctx: CostContext, poses: np.ndarray, accel: np.ndarray) -> float:
        if ctx.costmap is None:
            return 0.0
        return self.weight * float(np.count_nonzero(ctx.costmap.blocked(poses[:, :2], ctx.tau)))
