"""FixedCell: walk in one fixed cell of the interaction space (the last cell fallback, and an ablation)."""

from __future__ import annotations

from typing import Any

import numpy as np
import py_trees
from py_trees.ports import PortInformation

from bt_companion.model import Cell, Goal
from bt_companion.space import InteractionSpace
from bt_companion.tree.skill import Param, ParamError, Skill

Status = py_trees.common.Status


class FixedCell(Skill):
    """Turn a fixed (row, col) of the interaction space into a goal, whatever the scene.

    Rows and columns are 1-based as in the grid; a negative index counts from the far end
    (``col: -1`` is the last column), so one tree works for groups of any size. An index
    beyond a small grid is clamped to its edge, because a fallback that fails on a small
    grid would leave nothing but Stop. With ``require_safe`` the skill fails instead when
    that cell is unsafe (so a Stop sibling can take over).
    """

    INPUT_PORTS = {
        "space": PortInformation(data_type=InteractionSpace, required=True,
                                 description="the group's interaction space"),
    }
    OUTPUT_PORTS = {
        "goal": PortInformation(data_type=Goal, required=True, description="where to walk (the cell's centre)"),
        "cell": PortInformation(data_type=Cell, required=False, description="the cell used"),
        "source": PortInformation(data_type=str, required=False, description="'fixed'"),
    }
    PARAMETERS = {
        "row": Param(int, description="row m (1-based; negative counts from the last row)"),
        "col": Param(int, description="column n (1-based; negative counts from the last column)"),
        "require_safe": Param(bool, default=False, description="fail when the cell is flagged unsafe"),
    }

    def __init__(self, name: str | None = None, **params: Any) -> None:
        super().__init__(name=name, **params)
        if self.params.row == 0 or self.params.col == 0:
            raise ParamError("row and col are 1-based (or negative from the end); 0 is not a cell")

    def update(self) -> Status:
        space = self.read_input("space")
        if space is None:
            self.feedback_message = "no interaction space yet"
            return Status.FAILURE
        row = _resolve(self.params.row, space.n_rows)
        col = _resolve(self.params.col, space.n_cols)
        if self.params.require_safe and not space.is_safe(row, col):
            self.feedback_message = f"fixed cell (row {row}, col {col}) is unsafe"
            return Status.FAILURE
        cell = space.cell(row, col)
        yaw = space.heading
        self._set_output("cell", cell)
        self._set_output("source", "fixed")
        vx, vy = space.velocity  # the cell moves with the group
        self._set_output("goal", Goal(x=cell.x, y=cell.y, yaw=yaw, t=self.clock.now(), source="fixed", vx=vx, vy=vy))
        self.feedback_message = f"fixed cell (row {row}, col {col})"
        return Status.SUCCESS


def _resolve(index: int, size: int) -> int:
    """1-based index, negative from the end, clamped into 1..size."""
    i = index if index > 0 else size + 1 + index
    return int(np.clip(i, 1, size))


__all__ = ["FixedCell"]
