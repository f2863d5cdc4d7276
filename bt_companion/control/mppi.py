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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from bt_companion.control.cbf import ShieldResult, predict_people, shield
from bt_companion.control.costmap import LocalCostmap
from bt_companion.control.fused import FAR_AWAY_M, PEOPLE_BUCKET, batch_costs, pack_scalars
from bt_companion.control.motion import (
    MotionLimits,
    brake_accelerations,
    clamp_channels,
    rollout,
    rollout_one,
)
from bt_companion.model import Goal, RobotState, Track, VelocityCommand


@dataclass(frozen=True)
class MPPIConfig:
    """Sampling, horizon and cost weights; defaults are the paper's where it gives them."""

    samples: int = 1000
    horizon: int = 30
    dt: float = 0.1
    temperature: float = 5.0
    noise_sigma: tuple[float, float, float] = (1.5, 1.5, 2.0)  # std of sampled accelerations
    noise_scale_min: float = 0.1  # per-sample scale of sigma, log-uniform in [this, 1]
    w_x: float = 50.0
    w_y: float = 10.0
    w_yaw: float = 2.0
    w_o: float = 10000.0
    tau: float = 50.0
    w_cbf: float = 2000.0
    cbf_gamma: float = 0.2
    person_radius: float = 1.0
    w_acc: tuple[float, float, float] = (0.5, 0.5, 0.2)
    tracking_frame: str = "goal"  # "goal" (goal yaw, if any) or "odom" (the paper's global frame)
    people_range_m: float = 8.0
    noise_pool: int = 4
    seed: int = 0
    device: str = "cpu"  # "cpu", "cuda", "cuda:N" or "auto"
    compile: bool = False  # torch.compile the batch (fused.py): faster calls, tens of seconds to start
    threads: int | None = None  # torch intra-op threads during command(); None: leave torch's setting

    def __post_init__(self) -> None:
        if self.samples < 2:
            raise ValueError(f"MPPIConfig.samples must be >= 2, got {self.samples}")
        if self.horizon < 1:
            raise ValueError(f"MPPIConfig.horizon must be >= 1, got {self.horizon}")
        if not 0.0 < self.noise_scale_min <= 1.0:
            raise ValueError(f"MPPIConfig.noise_scale_min must be in (0, 1], got {self.noise_scale_min}")
        if self.noise_pool < 1:
            raise ValueError(f"MPPIConfig.noise_pool must be >= 1, got {self.noise_pool}")
        for name in ("dt", "temperature", "person_radius"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"MPPIConfig.{name} must be positive, got {value!r}")
        if not 0.0 < self.cbf_gamma <= 1.0:
            raise ValueError(f"MPPIConfig.cbf_gamma must be in (0, 1], got {self.cbf_gamma}")
        if len(self.noise_sigma) != 3 or min(self.noise_sigma) <= 0:
            raise ValueError(f"MPPIConfig.noise_sigma must be three positive numbers, got {self.noise_sigma}")
        if len(self.w_acc) != 3 or min(self.w_acc) < 0:
            raise ValueError(f"MPPIConfig.w_acc must be three non-negative numbers, got {self.w_acc}")
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"MPPIConfig.threads must be >= 1 or None, got {self.threads}")
        if self.tracking_frame not in ("goal", "odom"):
            raise ValueError(f"MPPIConfig.tracking_frame must be 'goal' or 'odom', got {self.tracking_frame!r}")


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
    safe: bool  # False: no admissible command satisfied the CBF; ``command`` brakes
    cbf_margin: float  # worst h(x1) - (1-gamma) h(x0) of the command (inf with nobody near)
    trajectory: np.ndarray  # (T+1, 3) predicted x, y, yaw of the plan, row 0 = now
    min_cost: float
    used_best_sample: bool  # the weighted average was unsafe; the best sample was taken
    people: int  # how many people the CBF considered


class MPPICBF:
    """The controller: keeps the warm-started nominal sequence and the buffers between calls."""

    def __init__(self, config: MPPIConfig | None = None, limits: MotionLimits | None = None) -> None:
        self.config = config or MPPIConfig()
        self.limits = limits or MotionLimits()
        cfg = self.config
        self.device = resolve_device(cfg.device)
        dev, f32 = self.device, torch.float32
        k, t = cfg.samples, cfg.horizon
        self._k, self._t = k, t
        col = lambda v: torch.tensor(v, dtype=f32, device=dev).view(3, 1, 1)  # noqa: E731
        self._a_max = col(self.limits.a_max)
        self._v_lo_t, self._v_hi_t = col(self.limits.v_min), col(self.limits.v_max)
        self._v_min = tuple(float(v) for v in self.limits.v_min)
        self._v_max = tuple(float(v) for v in self.limits.v_max)
        self._a_hi = tuple(float(v) for v in self.limits.a_max)
        self._a_lo = tuple(-v for v in self._a_hi)
        sigma = torch.tensor(cfg.noise_sigma, dtype=f32).view(3, 1, 1)
        self._ctrl_scale = (cfg.temperature / sigma**2).view(3, 1).to(dev)  # lambda Sigma^-1 (diagonal)
        self._w_acc = col(cfg.w_acc)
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
        self._buf = self._alloc(k)
        self._grid_key: tuple | None = None
        self._grid: torch.Tensor | None = None
        self._grid_src: np.ndarray | None = None
        self._fused = torch.compile(batch_costs, dynamic=False) if cfg.compile else None
        self._zero_grid = torch.zeros(((100 + 2) * (100 + 2),), dtype=f32, device=dev)
        self._last: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None
        # the nominal acceleration sequence, channel first like the samples: (3, T)
        self.U = torch.zeros((3, t), dtype=f32, device=dev)
        self._ctrl_const = torch.zeros((), dtype=f32, device=dev)
        self._v_prev: np.ndarray | None = None
        self._t_prev: float | None = None
        self._t_plan: float | None = None  # the time U[:, 0] starts at

    # -- buffers -------------------------------------------------------------------
    def _alloc(self, k: int) -> dict[str, torch.Tensor]:
        dev, f32, t = self.device, torch.float32, self._t
        kt = lambda: torch.empty((k, t), dtype=f32, device=dev)  # noqa: E731
        return {
            "a": torch.empty((3, k, t), dtype=f32, device=dev),
            "tmp3": torch.empty((3, k, t), dtype=f32, device=dev),
            "v": torch.empty((3, k, t), dtype=f32, device=dev),
            "x": kt(), "y": kt(), "yaw": kt(), "c": kt(), "s": kt(), "tmp": kt(), "tmp2": kt(),
            "cost": torch.empty((k,), dtype=f32, device=dev),
            "safety": torch.empty((k,), dtype=f32, device=dev),
            "w": torch.empty((k,), dtype=f32, device=dev),
        }

    def _people_buffers(self, k: int, p: int, bufs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, ...]:
        """(K, P, T) work space for the CBF, kept in ``bufs``, grown when more people appear."""
        n = k * p * self._t
        if "h" not in bufs or bufs["h"].numel() < n:
            for name in "hdq":
                bufs[name] = torch.empty((n,), dtype=torch.float32, device=self.device)
        return tuple(bufs[name][:n].view(k, p, self._t) for name in "hdq")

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
            a, cost, safety = self._fused(*self._fused_inputs(off, brake, v0_t, pose0, ctx))
            self._ctrl_const = (self.U * self.U * self._ctrl_scale).sum()
        else:
            a = b["a"]
            torch.add(self._pool[:, off: off + k], self.U.unsqueeze(1), out=a)
            clamp_channels(a, self._a_lo, self._a_hi)
            a[:, 0].copy_(self.U)
            a[:, 1].copy_(brake)
            rollout(a, v0_t, pose0, dt, self._v_min, self._v_max, out=b)
            self._costs(b, a, ctx)
            cost, safety = b["cost"], b["safety"]
        self._last = (a, cost, safety)  # the batch, for diagnostics and the CPU/CUDA check

        offset = self._cost_offset(goal)  # before U moves on
        w = b["w"]
        best = int(torch.argmin(cost))
        beta = float(cost[best])
        torch.mul(cost, -1.0 / cfg.temperature, out=w)
        # U + sum_k w_k (a_k - U) = sum_k w_k a_k, since the weights sum to one
        self.U.copy_(torch.matmul(torch.softmax(w, dim=0), a)).clamp_(-self._a_max[:, 0], self._a_max[:, 0])

        # the weighted average of a left and a right detour can run through the middle:
        # when it scores worse on safety than the best sample, take the best sample instead
        u_np = self.U.double().cpu().numpy()
        poses = rollout_one(u_np, v0, pose0, dt, lim)
        used_best = self._safety_one(poses, pose0, pred, costmap) > float(safety[best]) + 1e-3
        if used_best:
            self.U.copy_(a[:, best])
            u_np = self.U.double().cpu().numpy()
            poses = rollout_one(u_np, v0, pose0, dt, lim)
        traj = np.vstack([np.asarray(pose0)[None, :], poses])

        v_nom = lim.clamp_velocity(v0 + dt * u_np[:, 0])
        box = lim.admissible_box(v0, dt)
        res: ShieldResult = shield(
            v_nom, box, pose0, pred[:, 0], pred[:, 1] if len(pred) else pred[:, 0],
            dt, cfg.person_radius, cfg.cbf_gamma, costmap, cfg.tau,
        )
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
            min_cost=beta + offset,
            used_best_sample=used_best,
            people=len(people),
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
        if elapsed < 0.0 or elapsed > 3.0 * dt:
            self.U.zero_()
            self._t_plan = float(robot.t)
            return measured
        # shift by whole steps of plan time, so ticks faster than dt still move the plan on
        steps = min(int((robot.t - self._t_plan) / dt + 0.5), self._t)
        if steps > 0:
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
    ) -> dict:
        """Per-call constants of the cost, moved to the device once."""
        cfg, dev = self.config, self.device
        ctx: dict = {"goal": (float(goal.x), float(goal.y)), "yaw_d": goal.yaw}
        if cfg.tracking_frame == "goal" and goal.yaw is not None:
            cg, sg = math.cos(goal.yaw), math.sin(goal.yaw)
        else:
            cg, sg = 1.0, 0.0
        # w_x (c ex + s ey)^2 + w_y (-s ex + c ey)^2 = ex (qa ex + qc ey) + qb ey^2
        ctx["quad"] = (
            cfg.w_x * cg * cg + cfg.w_y * sg * sg,
            cfg.w_x * sg * sg + cfg.w_y * cg * cg,
            2.0 * (cfg.w_x - cfg.w_y) * cg * sg,
        )
        if len(pred):
            px = torch.tensor(pred[:, :, 0], dtype=torch.float32, device=dev)
            py = torch.tensor(pred[:, :, 1], dtype=torch.float32, device=dev)
            h0 = (px[:, 0] - pose0[0]) ** 2 + (py[:, 0] - pose0[1]) ** 2 - cfg.person_radius**2
            ctx["people"] = (px[:, 1:], py[:, 1:], h0)
        else:
            ctx["people"] = None
        ctx["grid"] = None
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
                ctx["grid"] = (self._grid, costmap.origin_x, costmap.origin_y, costmap.resolution, nx, ny)
        return ctx

    def _costs(self, b: dict[str, torch.Tensor], a: torch.Tensor, ctx: dict) -> None:
        """Fill b["cost"] (total) and b["safety"] (obstacle + CBF part) for every sample."""
        cfg = self.config
        x, y, yaw, tmp, tmp2, d1 = b["x"], b["y"], b["yaw"], b["tmp"], b["tmp2"], b["c"]
        cost, safety, tmp3 = b["cost"], b["safety"], b["tmp3"]
        k = x.shape[0]
        xd, yd = ctx["goal"]
        # tracking: w_x e_x'^2 + w_y e_y'^2 in the goal frame, as one quadratic form in odom errors
        torch.sub(x, xd, out=tmp)
        torch.sub(y, yd, out=tmp2)
        qa, qb, qc = ctx["quad"]
        torch.mul(tmp2, qc, out=d1)
        d1.add_(tmp, alpha=qa).mul_(tmp)
        d1.addcmul_(tmp2, tmp2, value=qb)
        if ctx["yaw_d"] is not None and cfg.w_yaw > 0:
            # w_yaw (1 - cos): the constant is dropped here (it cancels in the weights) and
            # added back to the reported cost by _cost_offset
            torch.sub(yaw, float(ctx["yaw_d"]), out=tmp2)
            tmp2.cos_()
            d1.add_(tmp2, alpha=-cfg.w_yaw)
        torch.sum(d1, dim=1, out=cost)
        # smoothness and MPPI control cost: sum a (w_acc a + lambda Sigma^-1 U), which is
        # w_acc a^2 + lambda U Sigma^-1 (a - U) up to the per-call constant lambda U Sigma^-1 U
        # (the same for every sample, so it cancels in the weights; _cost_offset adds it back)
        us = (self.U * self._ctrl_scale).unsqueeze(1)
        self._ctrl_const = (us.squeeze(1) * self.U).sum()
        torch.addcmul(us, a, self._w_acc, out=tmp3)
        tmp3.mul_(a)
        cost.add_(tmp3[0].sum(dim=1)).add_(tmp3[1].sum(dim=1)).add_(tmp3[2].sum(dim=1))
        safety.zero_()
        # obstacles: one gather in a zero-bordered indicator grid
        if ctx["grid"] is not None:
            grid, ox, oy, res, nx, ny = ctx["grid"]
            inv = 1.0 / res
            torch.mul(x, inv, out=tmp)
            tmp.add_(1.0 - ox * inv).floor_().clamp_(0, nx + 1)
            torch.mul(y, inv, out=tmp2)
            tmp2.add_(1.0 - oy * inv).floor_().clamp_(0, ny + 1)
            tmp2.add_(tmp, alpha=ny + 2)
            # index_select on a flat grid is ~8x faster than torch.take on the CPU
            hits = grid.index_select(0, tmp2.view(-1).long()).view(k, -1)
            safety.add_(hits.sum(dim=1), alpha=cfg.w_o)
        # CBF per person, people moving along their predicted paths
        if ctx["people"] is not None:
            px, py, h0 = ctx["people"]
            p = px.shape[0]
            h, d, q = self._people_buffers(k, p, b)
            # h without the -r^2: relu(g h_prev - h) = relu(c - z) with z = h' - g h'_prev and
            # c = (1 - g) r^2, and sum relu(c - z) = c N - sum min(z, c): three passes fewer
            torch.sub(x.unsqueeze(1), px.unsqueeze(0), out=h)
            h.square_()
            torch.sub(y.unsqueeze(1), py.unsqueeze(0), out=q)
            h.addcmul_(q, q)
            g = 1.0 - cfg.cbf_gamma
            torch.sub(h[:, :, 1:], h[:, :, :-1], alpha=g, out=d[:, :, 1:])
            h0p = (h0 + cfg.person_radius**2).unsqueeze(0)  # h' at the start, same for every sample
            torch.sub(h[:, :, 0], h0p, alpha=g, out=d[:, :, 0])
            c = cfg.cbf_gamma * cfg.person_radius**2
            d.clamp_(max=c)
            viol = d.view(k, -1).sum(dim=1).mul_(-1.0).add_(c * p * self._t)
            safety.add_(viol.clamp_(min=0.0), alpha=cfg.w_cbf)
        cost.add_(safety)

    def _fused_inputs(
        self, off: int, brake: torch.Tensor, v0_t: torch.Tensor, pose0: tuple[float, float, float], ctx: dict
    ) -> tuple:
        """Arguments of ``fused.batch_costs`` for this call: tensors only, people padded."""
        cfg, dev, k = self.config, self.device, self._k
        f32 = torch.float32
        special = torch.stack([self.U, brake], dim=1)
        if ctx["people"] is not None:
            px, py, h0 = ctx["people"]
            h0p = h0 + cfg.person_radius**2
        else:
            px = py = torch.zeros((0, self._t), dtype=f32, device=dev)
            h0p = torch.zeros((0,), dtype=f32, device=dev)
        pad = (-px.shape[0]) % PEOPLE_BUCKET or (PEOPLE_BUCKET if px.shape[0] == 0 else 0)
        if pad:
            # dummies far from the robot (not from the odom origin, where it may be)
            far = torch.full((pad, self._t), FAR_AWAY_M, dtype=f32, device=dev)
            px, py = torch.cat([px, far + pose0[0]]), torch.cat([py, far + pose0[1]])
            h0p = torch.cat([h0p, torch.full((pad,), 2 * FAR_AWAY_M**2, dtype=f32, device=dev)])
        qa, qb, qc = ctx["quad"]
        yaw_d = float(ctx["yaw_d"]) if ctx["yaw_d"] is not None else 0.0
        w_yaw = cfg.w_yaw if ctx["yaw_d"] is not None else 0.0
        if ctx["grid"] is not None:
            grid, ox, oy, res, _nx, ny = ctx["grid"]
            self._zero_grid = torch.zeros_like(grid) if self._zero_grid.shape != grid.shape else self._zero_grid
            w_o = cfg.w_o
        else:
            grid, ox, oy, res, ny, w_o = self._zero_grid, 0.0, 0.0, 1.0, 100, 0.0
        inv = 1.0 / res
        scal = pack_scalars([pose0[0], pose0[1], pose0[2], *ctx["goal"], qa, qb, qc, yaw_d, w_yaw,
                             inv, 1.0 - ox * inv, 1.0 - oy * inv, float(ny + 2), w_o, cfg.w_cbf], dev)
        return (
            self._pool[:, off + 2: off + k], special, self.U, -self._a_max, self._a_max,
            v0_t, self._v_lo_t, self._v_hi_t, scal, self._w_acc, self._ctrl_scale,
            px, py, h0p, grid, cfg.dt, cfg.cbf_gamma, cfg.person_radius,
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

    def _cost_offset(self, goal: Goal) -> float:
        """What the per-sample sums of the last batch leave out: constants shared by all samples.

        The facing cost's ``w_yaw`` per step, and minus MPPI's ``lambda U Sigma^-1 U`` (see
        _costs). Adding it gives the textbook cost, which the benchmark compares with
        pytorch_mppi's.
        """
        cfg = self.config
        yaw = cfg.w_yaw * self._t if goal.yaw is not None and cfg.w_yaw > 0 else 0.0
        return yaw - float(self._ctrl_const)

    def _safety_one(
        self, poses: np.ndarray, pose0: tuple[float, float, float], pred: np.ndarray,
        costmap: LocalCostmap | None,
    ) -> float:
        """Obstacle + CBF cost of one (T, 3) pose sequence, the same terms ``_costs`` sums."""
        cfg = self.config
        total = 0.0
        if costmap is not None:
            total += cfg.w_o * float(np.count_nonzero(costmap.blocked(poses[:, :2], cfg.tau)))
        if len(pred):
            xy = np.vstack([np.asarray(pose0[:2])[None, :], poses[:, :2]])  # (T+1, 2)
            d = xy[None, :, :] - pred  # (P, T+1, 2)
            h = np.einsum("ptk,ptk->pt", d, d) - cfg.person_radius**2
            viol = (1.0 - cfg.cbf_gamma) * h[:, :-1] - h[:, 1:]
            total += cfg.w_cbf * float(np.sum(np.maximum(viol, 0.0)))
        return total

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
