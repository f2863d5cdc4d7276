"""Omnidirectional motion model: body-frame (vx, vy, wz) with velocity and acceleration limits.

The controller's decision variable is the *acceleration* sequence, not the velocity
sequence. Why: a rollout that integrates clamped accelerations is dynamically feasible by
construction (every sampled trajectory respects both limits), the acceleration is the
action rate of the velocity command, so a quadratic cost on it is the smoothness cost the
paper's Shield-MPPI heritage asks for, and -- the reason it is fast -- velocity and pose
then follow from cumulative sums, with no Python loop over the horizon:

    a_t   = clamp(U_t + eps_t, -a_max, a_max)                    (3, K, T)
    v_t   = clamp(v_0 + dt * sum_{s<=t} a_s, v_min, v_max)          cumsum
    yaw_t = yaw_0 + dt * sum_{s<=t} wz_s                             cumsum
    p_t   = p_0 + dt * sum_{s<=t} R(yaw_{s-1}) [vx_s, vy_s]          cumsum

Clamping a cumulative sum is 1-Lipschitz, so |v_t - v_{t-1}| <= a_max dt still holds
after the velocity clamp. Position uses the heading at the start of each step (explicit
Euler), the same rule the shield and the tests use for the first step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from bt_companion.settings import check_settings, setting


@dataclass(frozen=True)
class MotionLimits:
    """Velocity and acceleration limits of the base (SI units, body frame).

    Defaults suit an AgileX Scout Mini in omnidirectional (mecanum) mode, slowed to
    walking speed: a person walks at 1.1-1.4 m/s, so 1.6 m/s forward lets the robot
    catch up while staying gentle.
    """

    vx_max: float = setting(1.6, "forward speed limit (m/s)", above=0.0)
    vx_min: float = setting(-0.6, "reverse speed limit (m/s, <= 0)", maximum=0.0)
    vy_max: float = setting(1.0, "lateral speed limit (m/s)", above=0.0)
    wz_max: float = setting(1.5, "yaw rate limit (rad/s)", above=0.0)
    ax_max: float = setting(2.0, "forward acceleration limit (m/s^2)", above=0.0)
    ay_max: float = setting(2.0, "lateral acceleration limit (m/s^2)", above=0.0)
    aw_max: float = setting(3.0, "yaw acceleration limit (rad/s^2)", above=0.0)
    # the bound vectors, derived in __post_init__ (not constructor arguments, not compared)
    _v_min: np.ndarray = field(init=False, repr=False, compare=False)
    _v_max: np.ndarray = field(init=False, repr=False, compare=False)
    _a_max: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_settings(self)
        # the bound vectors are read every tick: build them once (read-only, shared)
        for name, values in (
            ("_v_min", (self.vx_min, -self.vy_max, -self.wz_max)),
            ("_v_max", (self.vx_max, self.vy_max, self.wz_max)),
            ("_a_max", (self.ax_max, self.ay_max, self.aw_max)),
        ):
            arr = np.array(values, dtype=float)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    @property
    def v_min(self) -> np.ndarray:
        return self._v_min

    @property
    def v_max(self) -> np.ndarray:
        return self._v_max

    @property
    def a_max(self) -> np.ndarray:
        return self._a_max

    def clamp_velocity(self, v: np.ndarray) -> np.ndarray:
        return np.minimum(np.maximum(v, self._v_min), self._v_max)

    def admissible_box(self, v0: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the next command reachable from ``v0`` in one step of ``dt``.

        The box is never empty: ``v0`` is clamped into the velocity limits first, so a
        state measured slightly outside them (odometry noise) still yields a command.
        """
        v0 = self.clamp_velocity(np.asarray(v0, dtype=float))
        lo = np.maximum(self.v_min, v0 - self.a_max * dt)
        hi = np.minimum(self.v_max, v0 + self.a_max * dt)
        return lo, hi


def brake_accelerations(v0: np.ndarray, limits: MotionLimits, dt: float, horizon: int) -> np.ndarray:
    """(T, 3) accelerations that bring ``v0`` to rest as fast as the limits allow.

    Closed form per axis: |v_t| = max(|v_0| - a_max dt (t+1), 0), so the sequence is the
    exact time-optimal brake under the same integration rule as the rollout.
    """
    v0 = limits.clamp_velocity(np.asarray(v0, dtype=float))
    steps = np.arange(1, horizon + 1, dtype=float)[:, None]
    speed = np.maximum(np.abs(v0)[None, :] - limits.a_max[None, :] * dt * steps, 0.0)
    v = np.sign(v0)[None, :] * speed
    prev = np.vstack([v0[None, :], v[:-1]])
    return (v - prev) / dt


def clamp_channels(t: torch.Tensor, lo: Sequence[float], hi: Sequence[float]) -> torch.Tensor:
    """Clamp each (K, T) channel of a (3, K, T) tensor in place to scalar bounds.

    Why not ``torch.clamp(t, lo, hi)`` with broadcast tensor bounds: on the CPU that takes
    a slow generic path, about 20x slower than three scalar clamps over contiguous blocks.
    """
    for c in range(t.shape[0]):
        t[c].clamp_(lo[c], hi[c])
    return t


def rollout(
    accel: torch.Tensor,
    v0: torch.Tensor,
    pose0: tuple[float, float, float],
    dt: float,
    v_min: Sequence[float],
    v_max: Sequence[float],
    out: dict[str, torch.Tensor] | None = None,
) -> dict[str, torch.Tensor]:
    """Integrate (3, K, T) clamped accelerations into velocities and poses, vectorised.

    Channel-first layout: ``accel[0]`` is the (K, T) block of x accelerations, so every
    elementwise op below runs on contiguous memory. ``v0`` is a (3, 1, 1) tensor, ``v_min``
    and ``v_max`` three floats each. Returns a dict of (K, T) tensors ``x``, ``y``, ``yaw`` (pose *after* each step)
    and the (3, K, T) velocities ``v`` applied during each step. ``out`` holds buffers of
    those shapes (plus ``c``, ``s``, ``tmp`` (K, T)) to write into; the controller
    pre-allocates them once. Without it, new tensors are made.
    """
    _, k, t = accel.shape
    if out is None:
        out = {"v": torch.empty_like(accel)}
        out.update({n: accel.new_empty((k, t)) for n in ("x", "y", "yaw", "c", "s", "tmp")})
    v, x, y, yaw, c, s, tmp = (out[n] for n in ("v", "x", "y", "yaw", "c", "s", "tmp"))
    x0, y0, yaw0 = pose0
    torch.cumsum(accel, dim=2, out=v)
    v.mul_(dt).add_(v0)
    clamp_channels(v, v_min, v_max)
    vx, vy, wz = v[0], v[1], v[2]
    # heading after each step, then the heading at the start of it for the Euler position step
    torch.cumsum(wz, dim=1, out=yaw)
    yaw.mul_(dt).add_(yaw0)
    torch.sub(yaw, wz, alpha=dt, out=tmp)
    torch.cos(tmp, out=c)
    torch.sin(tmp, out=s)
    # world-frame velocity: x' = c vx - s vy ; y' = s vx + c vy
    torch.mul(c, vx, out=tmp)
    tmp.addcmul_(s, vy, value=-1.0)
    torch.cumsum(tmp, dim=1, out=x)
    x.mul_(dt).add_(x0)
    torch.mul(s, vx, out=tmp)
    tmp.addcmul_(c, vy)
    torch.cumsum(tmp, dim=1, out=y)
    y.mul_(dt).add_(y0)
    return out


def rollout_one(
    accel: np.ndarray, v0: np.ndarray, pose0: tuple[float, float, float], dt: float, limits: MotionLimits
) -> np.ndarray:
    """The same closed form for one (3, T) sequence in float64: (T, 3) poses after each step.

    The controller checks and publishes its nominal plan with this: for a single sequence
    thirty-element numpy ops cost a microsecond each, a torch dispatch several.
    """
    v = np.minimum(np.maximum(v0[:, None] + dt * np.cumsum(accel, axis=1), limits.v_min[:, None]),
                   limits.v_max[:, None])
    yaw = pose0[2] + dt * np.cumsum(v[2])
    start = yaw - dt * v[2]
    c, s = np.cos(start), np.sin(start)
    out = np.empty((accel.shape[1], 3))
    out[:, 0] = pose0[0] + dt * np.cumsum(c * v[0] - s * v[1])
    out[:, 1] = pose0[1] + dt * np.cumsum(s * v[0] + c * v[1])
    out[:, 2] = yaw
    return out


def step_pose(pose: tuple[float, float, float], v: np.ndarray, dt: float) -> tuple[float, float, float]:
    """One Euler step of the same model in float64: what a perfect base does with a command."""
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    return (x + dt * (c * v[0] - s * v[1]), y + dt * (s * v[0] + c * v[1]), yaw + dt * v[2])
