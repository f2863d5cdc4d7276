"""MPPI with a Control Barrier Function: the companion's tracking controller (paper §III-D).

One ``command()`` call samples K acceleration sequences around the warm-started nominal,
rolls them out in closed form (``motion.rollout``: cumulative sums, no loop over the
horizon), scores them with the paper's costs, takes the MPPI weighted average, and runs
the CBF shield on the first command. Costs per sample, summed over the T steps:

* tracking ``w_x e_x^2 + w_y e_y^2`` (paper eq. 6), errors in the goal's frame when the goal
  has a yaw (x along the group's heading, which is what the cell was chosen in), else odom;
* facing ``w_yaw (1 - cos(yaw - yaw_d))`` when the goal has a yaw (omnidirectional base:
  the heading is free, so this only keeps the robot looking where the group walks);
* obstacles ``w_o`` wherever the local costmap is >= tau (paper eq. 7, c_collision = 1);
* CBF ``w_cbf max(0, (1 - gamma) h_i(x_t) - h_i(x_{t+1}))`` per person and step, people
  predicted at constant velocity over the horizon (not frozen);
* smoothness ``w_acc a^2`` (the action rate of the velocity command) plus MPPI's own
  ``lambda U^T Sigma^-1 eps`` control term as pytorch_mppi computes it (summed without the
  per-call constant it contains; ``_cost_offset`` has it, and the benchmark checks that the
  two implementations agree on identical samples).

Speed: float32 throughout, every (K, T) buffer allocated once, noise drawn ahead into a
pool (each call takes a window at a seeded random offset, so the same seed gives the same
commands on any device), ``torch.inference_mode``. Each pooled sequence has its own noise
scale, log-uniform in [noise_scale_min, 1] x sigma: wide samples find detours, narrow ones
let the robot settle on the goal instead of stopping short (with one scale the final error
was 0.15 m, with the mixture 0.02 m). Two samples are not random: sample 0
is the nominal itself and sample 1 the hardest brake, so the update can always fall back
to one of them. When the weighted average scores worse on safety (obstacles + CBF) than
the best sample -- averaging a left and a right detour gives a path through the middle --
the best sample's sequence replaces it.

``MPPIConfig.shield = False`` (with ``w_cbf = 0``: the ablation without the CBF) sends the
MPPI command unprojected (``unshielded``); the command gate of ``control/gate.py`` is a
separate layer and stays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from bt_companion.control.cbf import ShieldResult, cbf_margin, predict_people, shield
from bt_companion.control.costmap import LocalCostmap
from bt_companion.control.costs import CostContext, CostTerm, GridRef, PeopleForecast, Workspace, cost_terms_from
from bt_companion.control.fused import make_batch_fn
from bt_companion.control.motion import (
    MotionLimits,
    brake_accelerations,
    clamp_channels,
    rollout,
    rollout_one,
)
from bt_companion.control.mppi_config import MPPIConfig
from bt_companion.model import Goal, RobotState, Track, VelocityCommand

# The weighted average is replaced by the best sample when its safety cost (obstacles +
# CBF, float64 check) exceeds the best sample's (float32 batch) by more than this: above
# float32 rounding of the two evaluations, far below one obstacle step (w_o) or any CBF
# violation that matters.
SAFETY_TOLERANCE = 1e-3
# A gap between calls longer than this many steps (a pause, a clock jump) drops the warm
# start: the plan starts afresh from the measured velocity.
WARM_START_MAX_GAP_STEPS = 3.0


def unshielded(
    nominal: np.ndarray, box: tuple[np.ndarray, np.ndarray], pose0: tuple[float, float, float],
    people0: np.ndarray, people1: np.ndarray, dt: float, radius: float, gamma: float,
) -> ShieldResult:
    """MPPI's command as it is (inside the admissible box), with the CBF margin it would have.

    What ``MPPIConfig.shield = False`` sends, for the ablation without the CBF: nothing
    projects the command, so it is always "feasible"; the margin is still reported (the same
    Euler step as the shield's) so a diagnostic can show how far the command breaks the
    condition.
    """
    lo, hi = (np.asarray(b, dtype=float) for b in box)
    cmd = np.clip(np.asarray(nominal, dtype=float), lo, hi)
    people0 = np.asarray(people0, dtype=float).reshape(-1, 2)
    if not len(people0):
        return ShieldResult(cmd, False, True, math.inf)
    x0, y0, yaw0 = pose0
    c, s = math.cos(yaw0), math.sin(yaw0)
    p0 = np.array([x0, y0])
    p1 = p0 + dt * np.array([c * cmd[0] - s * cmd[1], s * cmd[0] + c * cmd[1]])
    margins = cbf_margin(p0, p1, people0, np.asarray(people1, dtype=float).reshape(-1, 2), radius, gamma)
    return ShieldResult(cmd, False, True, float(np.min(margins)))


def _finite_pair(a: float, b: float) -> tuple[float, float]:
    """A goal's velocity, or standing still when either part is not a finite number."""
    a, b = float(a), float(b)
    return (a, b) if math.isfinite(a) and math.isfinite(b) else (0.0, 0.0)


def resolve_device(name: str) -> torch.device:
    """The torch device for a config value; a clear error when CUDA is asked for but absent."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, ValueError) as exc:
        raise ValueError(f"unknown torch device {name!r}: {exc}") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {name!r} was asked for but CUDA is not available (torch {torch.__version__})")
    if device.type not in ("cpu", "cuda"):
        raise ValueError(f"device {name!r}: only 'cpu' and 'cuda' are supported")
    return device


@dataclass(frozen=True)
class ControlResult:
    """One control step: the command to send and what led to it."""

    command: VelocityCommand
    nominal: VelocityCommand  # the MPPI command before the shield
    shield_active: bool
    safe: bool  # False: no admissible command satisfied the CBF; ``command`` brakes or escapes
    cbf_margin: float  # worst h(x1) - (1-gamma) h(x0) of the command (inf with nobody near)
    trajectory: np.ndarray  # (T+1, 3) predicted x, y, yaw of the plan, row 0 = now
    min_cost: float
    used_best_sample: bool  # the weighted average was unsafe; the best sample was taken
    people: int  # how many people the CBF considered
    escape: bool = False  # not safe, but ``command`` gets out of the violation faster than braking


class MPPICBF:
    """The controller: keeps the warm-started nominal sequence and the buffers between calls."""

    def __init__(
        self, config: MPPIConfig | None = None, limits: MotionLimits | None = None,
        terms: Sequence[CostTerm] | None = None,
    ) -> None:
        """``terms``: the cost terms to sum; None builds every registered term from ``config``."""
        self.config = config or MPPIConfig()
        self.limits = limits or MotionLimits()
        cfg = self.config
        self.device = resolve_device(cfg.device)
        dev, f32 = self.device, torch.float32
        k, t = cfg.samples, cfg.horizon
        self._k, self._t = k, t
        col = lambda v: torch.tensor(v, dtype=f32, device=dev).view(3, 1, 1)  # noqa: E731
        self._a_max = col(self.limits.a_max)
        self._u_lo, self._u_hi = -self._a_max[:, 0], self._a_max[:, 0]  # (3, 1): the nominal's clamp, built once
        self._v_lo_t, self._v_hi_t = col(self.limits.v_min), col(self.limits.v_max)
        self._v_min = tuple(float(v) for v in self.limits.v_min)
        self._v_max = tuple(float(v) for v in self.limits.v_max)
        self._a_hi = tuple(float(v) for v in self.limits.a_max)
        self._a_lo = tuple(-v for v in self._a_hi)
        self.terms: tuple[CostTerm, ...] = tuple(cost_terms_from(cfg) if terms is None else terms)
        names = [term.name for term in self.terms]
        if len(set(names)) != len(names):
            raise ValueError(f"cost terms must have distinct names, got {names}")
        for term in self.terms:
            term.bind(dev)
        self._active = tuple(term for term in self.terms if term.active)
        sigma = torch.tensor(cfg.noise_sigma, dtype=f32).view(3, 1, 1)
        # noise drawn once on the CPU with a seeded generator: identical on every device
        gen = torch.Generator().manual_seed(cfg.seed)
        pool_n = cfg.noise_pool * k
        pool = torch.randn((3, pool_n + k, t), generator=gen, dtype=f32) * sigma
        if cfg.noise_scale_min < 1.0:
            # a mixture of noise scales: wide samples find detours, narrow ones settle on the goal
            lo = math.log(cfg.noise_scale_min)
            scale = torch.exp(torch.rand((1, pool_n + k, 1), generator=gen, dtype=f32) * -lo + lo)
            pool.mul_(scale)
        self._pool = pool.to(dev)
        self._pool_n = pool_n
        self._rng = np.random.default_rng(cfg.seed)
        self._buf = Workspace.allocate(k, t, dev)
        self._grid_key: tuple | None = None
        self._grid: torch.Tensor | None = None
        self._grid_src: np.ndarray | None = None
        self._batch_fn, self._layout = make_batch_fn(self._active, cfg.dt)
        self._fused = torch.compile(self._batch_fn, dynamic=False) if cfg.compile else None
        self._last: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None
        self._last_ctx: CostContext | None = None
        self._offset = 0.0
        # the nominal acceleration sequence, channel first like the samples: (3, T)
        self.U = torch.zeros((3, t), dtype=f32, device=dev)
        self._v_prev: np.ndarray | None = None
        self._t_prev: float | None = None
        self._t_plan: float | None = None  # the time U[:, 0] starts at

    # -- public API ----------------------------------------------------------------
    def reset(self) -> None:
        """Forget the nominal sequence and the previous command (a new episode or goal source)."""
        self.U.zero_()
        self._v_prev = None
        self._t_prev = None
        self._t_plan = None

    @property
    def previous_command(self) -> np.ndarray | None:
        return None if self._v_prev is None else self._v_prev.copy()

    def sent(self, command: VelocityCommand) -> None:
        """What the base was actually told after ``command()`` (a command gate may have cut it).

        The next plan starts from the previous command, because the acceleration limit applies
        to what the base was told; if a gate braked, planning on from the controller's own
        command would assume a speed the robot does not have and plan too little braking or
        too much speed-up.
        """
        if self._v_prev is not None:
            self._v_prev = self.limits.clamp_velocity(np.array([command.vx, command.vy, command.wz], dtype=float))

    def command(
        self,
        robot: RobotState,
        goal: Goal,
        tracks: tuple[Track, ...] = (),
        costmap: LocalCostmap | None = None,
    ) -> ControlResult:
        """Plan from ``robot`` towards ``goal`` and return the (shielded) command to send now.

        With ``config.threads`` set, torch's intra-op thread count is that number for the
        duration of the call and restored after. Why: on a CPU shared with other busy
        processes, OpenMP's parallel regions wait for a descheduled worker, and a 1.5 ms
        command took 13-140 ms at 2 threads on the 2-core dev machine under load, against
        1.4 ms at 1 thread; an idle machine gains only ~10% from the second thread at K=1000.
        """
        n = self.config.threads
        if n is None or n == torch.get_num_threads():
            return self._command(robot, goal, tracks, costmap)
        old = torch.get_num_threads()
        torch.set_num_threads(n)
        try:
            return self._command(robot, goal, tracks, costmap)
        finally:
            torch.set_num_threads(old)

    @torch.inference_mode()
    def _command(
        self, robot: RobotState, goal: Goal, tracks: tuple[Track, ...], costmap: LocalCostmap | None
    ) -> ControlResult:
        cfg, lim = self.config, self.limits
        dt, k, t = cfg.dt, self._k, self._t
        values = (robot.t, robot.x, robot.y, robot.yaw, robot.vx, robot.vy, robot.wz, goal.x, goal.y)
        if not all(math.isfinite(float(v)) for v in values):
            raise ValueError(f"non-finite robot state or goal: robot={robot}, goal={goal}")
        if goal.yaw is not None and not math.isfinite(goal.yaw):
            raise ValueError(f"non-finite goal yaw: {goal}")
        v0 = self._initial_velocity(robot)
        pose0 = (float(robot.x), float(robot.y), float(robot.yaw))

        people = self._near(tracks, robot)
        pred = predict_people(people, robot.t, dt, t)  # (P, T+1, 2)
        ctx = self._context(pose0, goal, pred, costmap)
        v0_t = torch.tensor(v0, dtype=torch.float32, device=self.device).view(3, 1, 1)

        b = self._buf
        off = int(self._rng.integers(0, self._pool_n + 1))
        brake = torch.from_numpy(brake_accelerations(v0, lim, dt, t).T).to(self.U)
        if self._fused is not None:
            a, cost, safety = self._fused(*self._fused_inputs(off, brake, v0_t, ctx))
        else:
            a = b.a
            torch.add(self._pool[:, off: off + k], self.U.unsqueeze(1), out=a)
            clamp_channels(a, self._a_lo, self._a_hi)
            a[:, 0].copy_(self.U)
            a[:, 1].copy_(brake)
            rollout(a, v0_t, pose0, dt, self._v_min, self._v_max, out=b.rollout_buffers())
            self._costs(ctx)
            cost, safety = b.cost, b.safety
        self._last = (a, cost, safety)  # the batch, for diagnostics and the CPU/CUDA check
        self._last_ctx = ctx
        # what the per-sample sums leave out, before U moves on
        self._offset = float(sum((term.offset(ctx) for term in self._active if term.applies(ctx)), 0.0))

        w = b.w
        best = int(torch.argmin(cost))
        beta = float(cost[best])
        torch.mul(cost, -1.0 / cfg.temperature, out=w)
        # U + sum_k w_k (a_k - U) = sum_k w_k a_k, since the weights sum to one
        self.U.copy_(torch.matmul(torch.softmax(w, dim=0), a)).clamp_(self._u_lo, self._u_hi)

        # the weighted average of a left and a right detour can run through the middle:
        # when it scores worse on safety than the best sample, take the best sample instead
        u_np = self.U.double().cpu().numpy()
        poses = rollout_one(u_np, v0, pose0, dt, lim)
        used_best = self._safety_one(ctx, poses, u_np) > float(safety[best]) + SAFETY_TOLERANCE
        if used_best:
            self.U.copy_(a[:, best])
            u_np = self.U.double().cpu().numpy()
            poses = rollout_one(u_np, v0, pose0, dt, lim)
        traj = np.vstack([np.asarray(pose0)[None, :], poses])

        v_nom = lim.clamp_velocity(v0 + dt * u_np[:, 0])
        box = lim.admissible_box(v0, dt)
        people1 = pred[:, 1] if len(pred) else pred[:, 0]
        if cfg.shield:
            res: ShieldResult = shield(
                v_nom, box, pose0, pred[:, 0], people1, dt, cfg.person_radius, cfg.cbf_gamma, costmap, cfg.tau,
            )
        else:
            res = unshielded(v_nom, box, pose0, pred[:, 0], people1, dt, cfg.person_radius, cfg.cbf_gamma)
        cmd = res.command
        self._v_prev = cmd.copy()
        self._t_prev = float(robot.t)
        return ControlResult(
            command=VelocityCommand(float(cmd[0]), float(cmd[1]), float(cmd[2])),
            nominal=VelocityCommand(float(v_nom[0]), float(v_nom[1]), float(v_nom[2])),
            shield_active=res.active,
            safe=res.feasible,
            cbf_margin=res.min_margin,
            trajectory=traj,
            min_cost=beta + self._offset,
            used_best_sample=used_best,
            people=len(people),
            escape=res.escape,
        )

    # -- internals -----------------------------------------------------------------
    def _initial_velocity(self, robot: RobotState) -> np.ndarray:
        """The velocity the plan starts from, and shift the warm start by the time elapsed.

        The previous *command* is used while it is recent: the acceleration limit applies to
        what the base was told, and a measured velocity would make the plan jitter with
        odometry noise. After a gap (first call, a pause, a clock jump) the measured
        velocity is used and the nominal sequence starts afresh.
        """
        dt = self.config.dt
        measured = self.limits.clamp_velocity(np.array([robot.vx, robot.vy, robot.wz], dtype=float))
        if self._t_prev is None or self._v_prev is None or self._t_plan is None:
            self._t_plan = float(robot.t)
            return measured
        elapsed = robot.t - self._t_prev
        if elapsed < 0.0 or elapsed > WARM_START_MAX_GAP_STEPS * dt:
            self.U.zero_()
            self._t_plan = float(robot.t)
            return measured
        # shift by whole steps of plan time, so ticks faster than dt still move the plan on
        steps = min(int((robot.t - self._t_plan) / dt + 0.5), self._t)
        if steps > 0:
            if self.U.device.type == "cpu":  # the same copy through numpy's view: a tenth of torch's indexing cost
                u = self.U.numpy()
                u[:, :-steps] = u[:, steps:].copy()
                u[:, -steps:] = 0.0
            else:
                self.U[:, :-steps] = self.U[:, steps:].clone()
                self.U[:, -steps:] = 0.0
            self._t_plan += steps * dt
        return self._v_prev.copy()

    def _near(self, tracks: tuple[Track, ...], robot: RobotState) -> tuple[Track, ...]:
        """People close enough to matter over the horizon; a non-finite track is an error, not skipped."""
        rng2 = self.config.people_range_m ** 2
        near = []
        for tr in tracks:
            if not all(math.isfinite(float(v)) for v in (tr.t, tr.x, tr.y, tr.vx, tr.vy)):
                raise ValueError(f"non-finite track {tr.id}: t={tr.t} x={tr.x} y={tr.y} vx={tr.vx} vy={tr.vy}")
            if (tr.x - robot.x) ** 2 + (tr.y - robot.y) ** 2 <= rng2:
                near.append(tr)
        return tuple(near)

    def _context(
        self, pose0: tuple[float, float, float], goal: Goal, pred: np.ndarray, costmap: LocalCostmap | None
    ) -> CostContext:
        """Per-call inputs of the cost terms, moved to the device once."""
        cfg, dev = self.config, self.device
        people = None
        if len(pred):
            px = torch.tensor(pred[:, :, 0], dtype=torch.float32, device=dev)
            py = torch.tensor(pred[:, :, 1], dtype=torch.float32, device=dev)
            d0 = (px[:, 0] - pose0[0]) ** 2 + (py[:, 0] - pose0[1]) ** 2
            people = PeopleForecast(px=px[:, 1:], py=py[:, 1:], d0=d0)
        grid = None
        if costmap is not None:
            # the same map object is uploaded once (the skill rebuilds it only when points change)
            key = (costmap.origin_x, costmap.origin_y, costmap.resolution)
            if costmap.grid is not self._grid_src or key != self._grid_key:
                blocked = bool(np.any(costmap.grid >= cfg.tau))
                self._grid = torch.from_numpy(costmap.padded_indicator(cfg.tau)).to(dev).view(-1) if blocked else None
                self._grid_key = key
                self._grid_src = costmap.grid  # held, so its identity cannot be reused
            if self._grid is not None:
                nx, ny = costmap.grid.shape
                grid = GridRef(self._grid, costmap.origin_x, costmap.origin_y, costmap.resolution, nx, ny)
        return CostContext(
            pose0=pose0, goal_xy=(float(goal.x), float(goal.y)), goal_v=_finite_pair(goal.vx, goal.vy),
            goal_yaw=None if goal.yaw is None else float(goal.yaw), u=self.U.clone(), pred=pred,
            people=people, costmap=costmap, grid=grid, tau=cfg.tau, dt=cfg.dt, horizon=self._t, device=dev,
        )

    def _costs(self, ctx: CostContext) -> None:
        """Fill the workspace's ``cost`` (total) and ``safety`` (the safety terms' part) per sample."""
        b = self._buf
        b.cost.zero_()
        b.safety.zero_()
        for term in self._active:
            if term.applies(ctx):
                term.add_batch(ctx, b, b.safety if term.safety else b.cost)
        b.cost.add_(b.safety)

    def _fused_inputs(
        self, off: int, brake: torch.Tensor, v0_t: torch.Tensor, ctx: CostContext
    ) -> tuple:
        """Arguments of the pure batch function (``fused.make_batch_fn``) for this call."""
        special = torch.stack([self.U, brake], dim=1)
        return (
            self._pool[:, off + 2: off + self._k], special, self.U, -self._a_max, self._a_max,
            v0_t, self._v_lo_t, self._v_hi_t, self._layout.pack(ctx),
            tuple(term.tensors(ctx) for term in self._active),
        )

    def warm_up(self) -> float:
        """Compile (when ``config.compile``) for the common shapes now; returns the seconds it took.

        Runs a throw-away command with and without people and obstacles, then resets, so
        the first real tick does not stall on compilation.
        """
        import time

        t0 = time.perf_counter()
        robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0)
        people = (Track(id=0, t=0.0, x=2.0, y=0.0),)
        walls = LocalCostmap.from_points(np.array([[3.0, 1.0]]), (0.0, 0.0))
        for tracks, cm in (((), None), (people, walls)):
            self.command(robot, Goal(1.0, 0.0, 0.0), tracks, cm)
            self.reset()
        return time.perf_counter() - t0

    def _cost_offset(self) -> float:
        """What the per-sample sums of the last batch leave out: constants shared by all samples.

        The sum of the active terms' ``offset`` (the facing cost's ``w_yaw`` per step, minus
        MPPI's ``lambda U Sigma^-1 U``), taken before U moved on. Adding it gives the textbook
        cost, which the benchmark compares with pytorch_mppi's.
        """
        return self._offset

    def _safety_one(self, ctx: CostContext, poses: np.ndarray, accel: np.ndarray) -> float:
        """Safety cost of one trajectory ((T, 3) poses, (3, T) accelerations): the safety terms' ``one``."""
        return sum((term.one(ctx, poses, accel) for term in self._active if term.safety), 0.0)

    def score_one(self, ctx: CostContext, poses: np.ndarray, accel: np.ndarray) -> dict[str, float]:
        """Each active term's cost of one trajectory (as the batch counts it, offsets left out)."""
        return {term.name: term.one(ctx, poses, accel) for term in self._active}

    def goal_problem(
        self, robot: RobotState, goal: Goal, costmap: LocalCostmap | None, max_distance_m: float
    ) -> str | None:
        """Why ``goal`` cannot be tracked (out of reach, inside an obstacle, not finite), or None."""
        if not (math.isfinite(goal.x) and math.isfinite(goal.y)):
            return f"goal is not finite ({goal.x}, {goal.y})"
        dist = math.hypot(goal.x - robot.x, goal.y - robot.y)
        if dist > max_distance_m:
            return f"goal out of reach: {dist:.1f} m away (limit {max_distance_m:.1f} m)"
        if costmap is not None and bool(costmap.blocked(np.array([[goal.x, goal.y]]), self.config.tau)[0]):
            return f"goal ({goal.x:.2f}, {goal.y:.2f}) is inside an obstacle"
        return None
