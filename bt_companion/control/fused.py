"""The MPPI batch (rollout + costs) as one pure function, for ``torch.compile`` (opt-in).

Why a second form of the same maths: the eager controller writes into pre-allocated
buffers with in-place ops, which is the fastest eager style but opaque to the compiler;
this pure function lets inductor fuse the ~40 passes over the (3, K, T) samples into a few
loops (about 2x faster a command on the CPU at K=4000). It costs a compilation (tens of
seconds) per input signature, so it is off by default: tests and the sim start instantly,
and a robot that wants it pays once at start-up (``MPPICBF.warm_up``). Every per-call
number enters as a tensor and people are padded to a multiple of ``PEOPLE_BUCKET`` with
far-away dummies, so a moving goal or a person stepping into range does not recompile.
A test checks that this function and the eager path give the same costs.
"""

from __future__ import annotations

import torch

PEOPLE_BUCKET = 4
FAR_AWAY_M = 1.0e3  # a dummy person this far contributes exactly zero CBF cost


def batch_costs(
    noise: torch.Tensor,  # (3, K-2, T) noise for the random samples
    special: torch.Tensor,  # (3, 2, T) the nominal and the brake sequence
    u: torch.Tensor,  # (3, T) nominal accelerations
    a_lo: torch.Tensor, a_hi: torch.Tensor,  # (3, 1, 1)
    v0: torch.Tensor, v_lo: torch.Tensor, v_hi: torch.Tensor,  # (3, 1, 1)
    scal: torch.Tensor,  # (16,) per-call scalars, in the order MPPICBF._fused_inputs packs them
    w_acc: torch.Tensor, ctrl_scale: torch.Tensor,  # (3, 1, 1), (3, 1)
    px: torch.Tensor, py: torch.Tensor, h0p: torch.Tensor,  # (P, T), (P, T), (P,)
    grid: torch.Tensor,  # flat zero-bordered indicator
    dt: float, gamma: float, radius: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Samples ``a`` (3, K, T), total cost and safety (obstacle + CBF) cost per sample.

    The same terms as ``MPPICBF._costs``, leaving out the same per-call constants, so the
    two are interchangeable; see that method for what each term means.
    """
    x0, y0, yaw0, xd, yd, qa, qb, qc, yaw_d, w_yaw = (scal[i] for i in range(10))
    inv, offx, offy, nyp = scal[10], scal[11], scal[12], scal[13]
    a = torch.cat([special, torch.clamp(noise + u.unsqueeze(1), a_lo, a_hi)], dim=1)
    v = torch.clamp(torch.cumsum(a, dim=2) * dt + v0, v_lo, v_hi)
    yaw = torch.cumsum(v[2], dim=1) * dt + yaw0
    start = yaw - dt * v[2]
    c, s = torch.cos(start), torch.sin(start)
    x = torch.cumsum(c * v[0] - s * v[1], dim=1) * dt + x0
    y = torch.cumsum(s * v[0] + c * v[1], dim=1) * dt + y0
    ex, ey = x - xd, y - yd
    track = ex * (qa * ex + qc * ey) + qb * ey * ey - w_yaw * torch.cos(yaw - yaw_d)
    cost = track.sum(dim=1) + (a * (w_acc * a + (u * ctrl_scale).unsqueeze(1))).sum(dim=(0, 2))
    n_rows = grid.numel() // nyp.long()
    ix = torch.clamp(torch.floor(x * inv + offx), 0, n_rows - 1)
    iy = torch.clamp(torch.floor(y * inv + offy), 0, nyp - 1)
    hits = grid[(ix * nyp + iy).long()]
    safety = scal.new_tensor(0.0) + hits.sum(dim=1) * scal[14]
    h = (x.unsqueeze(1) - px.unsqueeze(0)) ** 2 + (y.unsqueeze(1) - py.unsqueeze(0)) ** 2
    h_prev = torch.cat([h0p.view(1, -1, 1).expand(h.shape[0], -1, 1), h[:, :, :-1]], dim=2)
    viol = torch.clamp((1.0 - gamma) * h_prev - h + gamma * radius * radius, min=0.0)
    safety = safety + scal[15] * viol.sum(dim=(1, 2))
    return a, cost + safety, safety


def pack_scalars(values: list[float], device: torch.device) -> torch.Tensor:
    """The per-call numbers as one float32 tensor (a compiled function never sees a Python float)."""
    return torch.tensor(values, dtype=torch.float32, device=device)
