"""The MPPI batch (rollout + cost terms) as one pure function, for ``torch.compile`` (opt-in).

Why a second form of the same maths: the eager controller writes into pre-allocated
buffers with in-place ops, which is the fastest eager style but opaque to the compiler;
this pure function lets inductor fuse the ~40 passes over the (3, K, T) samples into a few
loops (about 2x faster a command on the CPU at K=4000). It costs a compilation (tens of
seconds) per input signature, so it is off by default: tests and the sim start instantly,
and a robot that wants it pays once at start-up (``MPPICBF.warm_up``).

Each cost term supplies its own pure form (``CostTerm.pure``). Every per-call number
enters as a tensor: the terms' named scalars (``CostTerm.SCALARS``) travel packed in one
tensor, laid out by ``ScalarLayout`` from the names (no hand-kept positions), and each
term's per-call tensors have fixed shapes (people padded with far-away dummies, a stand-in
grid without a costmap), so a moving goal or a person stepping into range does not
recompile. A test checks that this function and the eager path give the same costs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch

from bt_companion.control.costs.base import CostContext, CostTerm, Rollout

BatchFn = Callable[..., tuple[torch.Tensor, torch.Tensor, torch.Tensor]]


class ScalarLayout:
    """Where each term's named scalars sit in the one packed tensor (pose0 first)."""

    POSE = ("x0", "y0", "yaw0")

    def __init__(self, terms: Sequence[CostTerm]) -> None:
        self.terms = tuple(terms)
        self.slots: list[tuple[tuple[str, int], ...]] = []
        i = len(self.POSE)
        for term in self.terms:
            self.slots.append(tuple((name, i + j) for j, name in enumerate(term.SCALARS)))
            i += len(term.SCALARS)
        self.size = i

    def pack(self, ctx: CostContext) -> torch.Tensor:
        """The per-call numbers as one float32 tensor (a compiled function never sees a Python float)."""
        values = list(ctx.pose0)
        for term in self.terms:
            given = term.scalars(ctx)
            if set(given) != set(term.SCALARS):
                raise ValueError(f"cost term {term.name!r}: scalars() gave {sorted(given)}, "
                                 f"SCALARS declares {sorted(term.SCALARS)}")
            values.extend(float(given[name]) for name in term.SCALARS)
        return torch.tensor(values, dtype=torch.float32, device=ctx.device)


def make_batch_fn(terms: Sequence[CostTerm], dt: float) -> tuple[BatchFn, ScalarLayout]:
    """The pure batch function over ``terms`` (the active ones, fixed), and its scalar layout."""
    layout = ScalarLayout(terms)
    plan = tuple(zip(layout.terms, layout.slots, strict=True))

    def batch_costs(
        noise: torch.Tensor,  # (3, K-2, T) noise for the random samples
        special: torch.Tensor,  # (3, 2, T) the nominal and the brake sequence
        u: torch.Tensor,  # (3, T) nominal accelerations
        a_lo: torch.Tensor, a_hi: torch.Tensor,  # (3, 1, 1)
        v0: torch.Tensor, v_lo: torch.Tensor, v_hi: torch.Tensor,  # (3, 1, 1)
        scal: torch.Tensor,  # packed by ``layout.pack``
        tensors: tuple[dict[str, torch.Tensor], ...],  # per term, ``CostTerm.tensors``
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Samples ``a`` (3, K, T), total cost and safety cost per sample, as the eager path."""
        a = torch.cat([special, torch.clamp(noise + u.unsqueeze(1), a_lo, a_hi)], dim=1)
        v = torch.clamp(torch.cumsum(a, dim=2) * dt + v0, v_lo, v_hi)
        yaw = torch.cumsum(v[2], dim=1) * dt + scal[2]
        start = yaw - dt * v[2]
        c, s = torch.cos(start), torch.sin(start)
        x = torch.cumsum(c * v[0] - s * v[1], dim=1) * dt + scal[0]
        y = torch.cumsum(s * v[0] + c * v[1], dim=1) * dt + scal[1]
        r = Rollout(a, v, x, y, yaw)
        cost = scal.new_zeros(a.shape[1])
        safety = scal.new_zeros(a.shape[1])
        for (term, slots), tens in zip(plan, tensors, strict=True):
            part = term.pure(r, {name: scal[i] for name, i in slots}, tens)
            if term.safety:
                safety = safety + part
            else:
                cost = cost + part
        return a, cost + safety, safety

    return batch_costs, layout
