"""Control Barrier Function per person, and the shield on the command actually sent.

Barrier (paper eq. 8): ``h_i(p) = |p - p_i|^2 - r^2`` with r = 1.0 m, the edge of the
person's intimate zone. Discrete-time condition (Shield-MPPI, Yin et al. 2023):

    h_i(x_{t+1}) >= (1 - gamma) h_i(x_t)          for every person i,

which keeps h positive forever once it is, while letting it shrink by at most a
fraction gamma per step. MPPI carries it as a cost on every sample and step; the
shield below enforces it exactly on the first command.

The shield is a closed-form projection, not Shield-MPPI's gradient repair. Why: with
the Euler step the next position is affine in the body velocity (vx, vy), so each
person's condition is "stay outside a disc" in velocity space, and the admissible
commands (velocity and acceleration limits) are a box. The nearest admissible point to
the nominal command over "box minus discs" is attained at the nominal itself, at a
radial projection onto a circle, at a perpendicular foot on a box edge, or at a vertex
(box corner, circle-edge or circle-circle intersection); the shield enumerates exactly
these candidates, so it finds a command that satisfies the condition whenever one
exists, in a few microseconds and with no iteration count to tune. The yaw rate does
not move the first position, so it passes through unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bt_companion.control.costmap import LocalCostmap
from bt_companion.model import Track

# Candidates on a circle are also placed this hair outside it (relative, then absolute), so a
# command exactly on the boundary (the equality case of the condition) is not lost to rounding.
CIRCLE_OUTSET_REL = 1e-7
CIRCLE_OUTSET_ABS = 1e-9
# With no command keeping the condition, the least-violating one is also sought on an
# N x N grid of the admissible box (the candidates alone can miss an interior escape).
ESCAPE_GRID_N = 9


def predict_people(tracks: tuple[Track, ...], t0: float, dt: float, horizon: int) -> np.ndarray:
    """(P, T+1, 2) positions of each person at t0 + k dt, k = 0..T, at constant velocity.

    The prediction starts from each track's own time stamp, so a track that is a few
    ticks old is moved forward to the robot's time rather than used where it was.
    """
    if not tracks:
        return np.zeros((0, horizon + 1, 2))
    pos = np.array([[tr.x, tr.y] for tr in tracks], dtype=float)
    vel = np.array([[tr.vx, tr.vy] for tr in tracks], dtype=float)
    age = np.array([t0 - tr.t for tr in tracks], dtype=float)
    times = age[:, None] + dt * np.arange(horizon + 1, dtype=float)[None, :]
    out = pos[:, None, :] + vel[:, None, :] * times[:, :, None]
    if not np.all(np.isfinite(out)):
        raise ValueError("a track has a non-finite position, velocity or time stamp")
    return out


def barrier(p: np.ndarray, people: np.ndarray, radius: float) -> np.ndarray:
    """h_i for a position (2,) against people (P, 2)."""
    d = people - np.asarray(p, dtype=float)[None, :]
    return np.einsum("ij,ij->i", d, d) - radius * radius


def cbf_margin(
    p0: np.ndarray, p1: np.ndarray, people0: np.ndarray, people1: np.ndarray, radius: float, gamma: float
) -> np.ndarray:
    """Per person h(x1) - (1 - gamma) h(x0): the condition holds where it is >= 0."""
    return barrier(p1, people1, radius) - (1.0 - gamma) * barrier(p0, people0, radius)


@dataclass(frozen=True)
class ShieldResult:
    """What the shield did to the nominal command."""

    command: np.ndarray  # (3,) body-frame vx, vy, wz
    active: bool  # the command differs from the nominal one
    feasible: bool  # some admissible command satisfies every person's condition
    min_margin: float  # worst-case h(x1) - (1-gamma) h(x0) of the returned command (inf: nobody near)
    escape: bool = False  # infeasible, and the command moves away better than braking would


def _circle_line_points(c: np.ndarray, rad: float, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Intersections of circle (c, rad) with segment a-b."""
    d = b - a
    f = a - c
    aa = float(d @ d)
    if aa <= 0.0:
        return np.zeros((0, 2))
    bb = 2.0 * float(f @ d)
    cc = float(f @ f) - rad * rad
    disc = bb * bb - 4.0 * aa * cc
    if disc < 0.0:
        return np.zeros((0, 2))
    sq = math.sqrt(disc)
    ts = np.array([(-bb - sq) / (2 * aa), (-bb + sq) / (2 * aa)])
    ts = ts[(ts >= 0.0) & (ts <= 1.0)]
    return a[None, :] + ts[:, None] * d[None, :]


def _circle_circle_points(c1: np.ndarray, r1: float, c2: np.ndarray, r2: float) -> np.ndarray:
    d = float(np.linalg.norm(c2 - c1))
    if d <= 0.0 or d > r1 + r2 or d < abs(r1 - r2):
        return np.zeros((0, 2))
    a = (r1 * r1 - r2 * r2 + d * d) / (2 * d)
    h = math.sqrt(max(r1 * r1 - a * a, 0.0))
    e = (c2 - c1) / d
    m = c1 + a * e
    n = np.array([-e[1], e[0]])
    return np.stack([m + h * n, m - h * n])


def shield(
    nominal: np.ndarray,
    box: tuple[np.ndarray, np.ndarray],
    pose0: tuple[float, float, float],
    people0: np.ndarray,
    people1: np.ndarray,
    dt: float,
    radius: float,
    gamma: float,
    costmap: LocalCostmap | None = None,
    tau: float = 50.0,
) -> ShieldResult:
    """Return the admissible command nearest to ``nominal`` that satisfies every CBF condition.

    ``box`` is (lo, hi) of the admissible (vx, vy, wz) for this step. ``people0``/``people1``
    are (P, 2) positions now and one step ahead. When a costmap is given, candidates whose
    next position is blocked are dropped if any unblocked one satisfies the condition
    (people first, because the CBF is the hard guarantee and the costmap a cost). When no
    admissible command satisfies the condition, the result is the admissible command that
    violates it least (braking when nothing does better), reported ``feasible=False``.
    """
    nominal = np.asarray(nominal, dtype=float)
    lo, hi = (np.asarray(b, dtype=float) for b in box)
    nominal = np.clip(nominal, lo, hi)
    x0, y0, yaw0 = pose0
    p0 = np.array([x0, y0])
    if costmap is not None and bool(costmap.blocked(p0[None, :], tau)[0]):
        # already inside the inflated band: every next cell may be blocked, and jerking to a
        # box corner would not help; leave the way out to MPPI's obstacle cost
        costmap = None
    people0 = np.asarray(people0, dtype=float).reshape(-1, 2)
    people1 = np.asarray(people1, dtype=float).reshape(-1, 2)
    if len(people0) == 0 and costmap is None:
        return ShieldResult(nominal, False, True, math.inf)
    c, s = math.cos(yaw0), math.sin(yaw0)
    rot = np.array([[c, -s], [s, c]])  # body -> odom
    h0 = barrier(p0, people0, radius)
    # |p0 + dt R u - q1|^2 >= r^2 + (1-gamma) h0  <=>  |u - c_i| >= rho_i  in body velocity
    rhs = radius * radius + (1.0 - gamma) * h0
    active_people = rhs > 0.0
    centres = ((people1 - p0[None, :]) / dt) @ rot  # rows: R^T (q1 - p0) / dt
    rho = np.sqrt(np.maximum(rhs, 0.0)) / dt

    def margins(u: np.ndarray) -> np.ndarray:
        """(N, P) condition margins for (N, 2) candidate velocities, in barrier units."""
        p1 = p0[None, :] + dt * (u @ rot.T)
        d = p1[:, None, :] - people1[None, :, :]
        return np.einsum("npk,npk->np", d, d) - rhs[None, :]

    def worst(m: np.ndarray) -> float:
        return float(np.min(m)) if m.size else math.inf

    u_nom = nominal[:2]
    m_nom = margins(u_nom[None, :])[0]
    tol = 1e-9 * max(1.0, float(np.max(np.abs(rhs)))) if rhs.size else 0.0
    nominal_blocked = costmap is not None and bool(
        costmap.blocked((p0 + dt * rot @ u_nom)[None, :], tau)[0]
    )
    if np.all(m_nom >= -tol) and not nominal_blocked:
        return ShieldResult(nominal, False, True, worst(m_nom))

    lo2, hi2 = lo[:2], hi[:2]
    corners = np.array([[lo2[0], lo2[1]], [hi2[0], lo2[1]], [hi2[0], hi2[1]], [lo2[0], hi2[1]]])
    edges = [(corners[i], corners[(i + 1) % 4]) for i in range(4)]
    cands: list[np.ndarray] = [u_nom[None, :], corners, np.clip(np.zeros(2), lo2, hi2)[None, :]]
    for a, b in edges:
        d = b - a
        dd = float(d @ d)
        t = 0.0 if dd <= 0.0 else float(np.clip((u_nom - a) @ d / dd, 0.0, 1.0))
        cands.append((a + t * d)[None, :])
    # on each circle, and a hair outside it so the equality case is not lost to rounding where
    # the exact point comes out a rounding error inside: the exact ones keep the optimum exact
    # (an edge crossing a circle at a grazing angle moves far along the edge for a hair of radius)
    idx = np.flatnonzero(active_people)
    for radii in (rho, rho * (1.0 + CIRCLE_OUTSET_REL) + CIRCLE_OUTSET_ABS):
        for i in idx:
            off = u_nom - centres[i]
            norm = float(np.linalg.norm(off))
            direction = off / norm if norm > 1e-12 else -centres[i] / max(float(np.linalg.norm(centres[i])), 1e-12)
            cands.append(np.stack([centres[i] + radii[i] * direction, centres[i] - radii[i] * direction]))
            for a, b in edges:
                cands.append(_circle_line_points(centres[i], radii[i], a, b))
        for n_, i in enumerate(idx):
            for j in idx[n_ + 1:]:
                cands.append(_circle_circle_points(centres[i], radii[i], centres[j], radii[j]))
    u = np.vstack([cc for cc in cands if len(cc)])
    in_box = np.all((u >= lo2 - 1e-12) & (u <= hi2 + 1e-12), axis=1)
    u = np.clip(u[in_box], lo2, hi2)
    m = margins(u)
    ok = np.all(m >= -tol, axis=1)
    if costmap is not None and ok.any():
        free = ~costmap.blocked(p0[None, :] + dt * (u @ rot.T), tau)
        if (ok & free).any():
            ok &= free
    if not ok.any():
        # No admissible command keeps the condition. Standing still is not always the safe
        # choice (a person may be walking at the robot), so take the admissible command that
        # violates it least (largest worst-case margin), over the candidates and a grid of the
        # box; brake only when that is as good as anything else.
        gx, gy = np.meshgrid(np.linspace(lo2[0], hi2[0], ESCAPE_GRID_N), np.linspace(lo2[1], hi2[1], ESCAPE_GRID_N))
        escape = np.vstack([u, np.stack([gx.ravel(), gy.ravel()], axis=1)])
        m_escape = margins(escape).min(axis=1)
        if costmap is not None:
            free = ~costmap.blocked(p0[None, :] + dt * (escape @ rot.T), tau)
            if free.any():
                m_escape = np.where(free, m_escape, -np.inf)
        brake = np.clip(np.zeros(3), lo, hi)
        m_brake = float(margins(brake[None, :2])[0].min()) if people0.size else math.inf
        k = int(np.argmax(m_escape))
        if m_escape[k] <= m_brake + 1e-9:
            return ShieldResult(brake, True, False, m_brake)
        out = brake.copy()
        out[:2] = escape[k]
        return ShieldResult(out, True, False, float(m_escape[k]), escape=True)
    u_ok, m_ok = u[ok], m[ok]
    best = int(np.argmin(np.sum((u_ok - u_nom[None, :]) ** 2, axis=1)))
    out = nominal.copy()
    out[:2] = u_ok[best]
    changed = not np.allclose(out, nominal, rtol=0.0, atol=1e-9)
    return ShieldResult(out, changed, True, worst(m_ok[best]))
