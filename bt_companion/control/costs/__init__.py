"""MPPI cost terms as small units, in the manner of Nav2's critics.

Each term is one class (``base.CostTerm``) with its weight, an ``enabled`` flag, its eager
batch form, its pure (fused / torch.compile) form and its single-trajectory form; the
controller sums the active terms of the registry. The built-in terms, in order:

* ``tracking`` (tracking.py): goal-frame quadratic ``w_x e_x^2 + w_y e_y^2``;
* ``facing`` (facing.py): ``w_yaw (1 - cos(yaw - yaw_d))``;
* ``control`` (control.py): smoothness ``w_acc a^2`` plus MPPI's control term;
* ``obstacle`` (obstacle.py, safety): ``w_o`` per step on a costmap cell >= tau;
* ``cbf`` (barrier.py, safety): the discrete CBF condition's violation per person and step.

Adding a term: subclass ``CostTerm`` (``name``, ``pure``, ``one``, optionally ``SCALARS`` +
``scalars`` for per-call numbers and a faster ``add_batch``), then ``register_cost_term(Cls)``.
"""

from __future__ import annotations

from bt_companion.control.costs.barrier import CBFCost
from bt_companion.control.costs.base import (
    COST_TERMS,
    CostContext,
    CostTerm,
    GridRef,
    PeopleForecast,
    Rollout,
    Workspace,
    cost_terms_from,
    register_cost_term,
    unregister_cost_term,
)
from bt_companion.control.costs.control import ControlCost
from bt_companion.control.costs.facing import FacingCost
from bt_companion.control.costs.obstacle import ObstacleCost
from bt_companion.control.costs.tracking import TrackingCost

for _cls in (TrackingCost, FacingCost, ControlCost, ObstacleCost, CBFCost):
    register_cost_term(_cls)

__all__ = [
    "COST_TERMS", "CBFCost", "ControlCost", "CostContext", "CostTerm", "FacingCost", "GridRef", "ObstacleCost",
    "PeopleForecast", "Rollout", "TrackingCost", "Workspace", "cost_terms_from", "register_cost_term",
    "unregister_cost_term",
]
