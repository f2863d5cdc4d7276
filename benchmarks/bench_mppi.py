"""Benchmark: bt_companion's MPPI-CBF against pytorch_mppi 0.9.1 on the identical problem.

Both controllers get the same motion model (acceleration controls, clamped velocity
integrator, Euler pose), the same costs (tracking w_x/w_y in the goal frame, facing,
acceleration, MPPI control term, costmap indicator >= tau times w_o, per-person discrete
CBF with people moving at constant velocity), the same costmap, K, T, dt, temperature,
noise covariance, device and thread count. pytorch_mppi gets the model as its
``dynamics``/``running_cost`` callbacks, its state augmented with the velocity integrator,
the previous position (the CBF needs it) and the time (the people forecast needs it).
Before timing, the script feeds the same sampled sequences to both cost evaluations and
prints the largest relative difference, so the "identical problem" claim is checked, not
asserted.

What is timed: one ``command()`` call, median over interleaved rounds (each round runs every
controller in turn for a few calls, so a neighbour's load spike hits all of them alike).
Three ratios are printed: of the overall medians, the median of the per-round (paired)
ratios, and of the best round medians; on a shared machine the paired one is the steadiest. Ours includes
the shield, the safety fallback and the best-trajectory extraction; pytorch_mppi's does
not have them. The ratio lines come last.

    .venv/bin/python benchmarks/bench_mppi.py                     # K=1000,4000 on 2 threads
    .venv/bin/python benchmarks/bench_mppi.py --device cuda --samples 1000 4000 16384
    .venv/bin/python benchmarks/bench_mppi.py --no-compiled       # skip torch.compile (slow start)
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import torch

from bt_companion.control.costmap import LocalCostmap
from bt_companion.control.motion import MotionLimits
from bt_companion.control.mppi import MPPICBF, MPPIConfig, resolve_device
from bt_companion.model import Goal, RobotState, Track


def problem() -> tuple[RobotState, Goal, tuple[Track, ...], LocalCostmap]:
    """A companion scene: the robot walking beside three people past a wall and a pillar."""
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.1, vx=0.8, vy=0.1, wz=0.05)
    goal = Goal(x=3.0, y=1.2, yaw=0.0, t=0.0)
    tracks = (
        Track(id=1, t=0.0, x=1.0, y=1.5, vx=1.0, vy=0.0),
        Track(id=2, t=0.0, x=0.6, y=2.3, vx=1.0, vy=0.05),
        Track(id=3, t=0.0, x=4.0, y=-1.5, vx=-0.3, vy=0.9),  # a passer-by crossing
    )
    wall = np.array([[x, -1.2] for x in np.arange(-2.0, 6.0, 0.05)])
    angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    pillar = np.stack([2.5 + 0.3 * np.cos(angles), 0.2 + 0.3 * np.sin(angles)], axis=1)
    costmap = LocalCostmap.from_points(np.vstack([wall, pillar]), (robot.x, robot.y))
    return robot, goal, tracks, costmap


def make_pytorch_mppi(cfg: MPPIConfig, limits: MotionLimits, robot: RobotState, goal: Goal,
                      tracks: tuple[Track, ...], costmap: LocalCostmap, device: torch.device):
    """pytorch_mppi.MPPI set up with the same model and costs, step by step."""
    from pytorch_mppi import MPPI

    f32 = torch.float32
    dt, t_h = cfg.dt, cfg.horizon
    # people at time tau after now: p + v (tau + age), the same constant-velocity model as ours;
    # the time rides in the state so the callbacks need no step index (one graph under compile)
    pos = torch.tensor([[tr.x, tr.y] for tr in tracks], dtype=f32, device=device)
    vel = torch.tensor([[tr.vx, tr.vy] for tr in tracks], dtype=f32, device=device)
    age = torch.tensor([robot.t - tr.t for tr in tracks], dtype=f32, device=device)
    p_now = pos + vel * age[:, None]
    pxn, pyn, vxp, vyp = p_now[:, 0], p_now[:, 1], vel[:, 0], vel[:, 1]
    grid = torch.from_numpy(costmap.padded_indicator(cfg.tau)).to(device).view(-1)
    nx_, ny_ = costmap.grid.shape
    ox, oy, inv = costmap.origin_x, costmap.origin_y, 1.0 / costmap.resolution
    v_min = torch.tensor(limits.v_min, dtype=f32, device=device)
    v_max = torch.tensor(limits.v_max, dtype=f32, device=device)
    a_max = torch.tensor(limits.a_max, dtype=f32, device=device)
    w_acc = torch.tensor(cfg.w_acc, dtype=f32, device=device)
    cg, sg = float(np.cos(goal.yaw)), float(np.sin(goal.yaw))
    r2, g = cfg.person_radius ** 2, 1.0 - cfg.cbf_gamma

    def dynamics(state: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        # state: x, y, yaw, velocity integrator (3), previous x, previous y, time since now
        integ = state[:, 3:6] + u * dt
        v = torch.clamp(integ, v_min, v_max)
        c, s = torch.cos(state[:, 2]), torch.sin(state[:, 2])
        x = state[:, 0] + dt * (c * v[:, 0] - s * v[:, 1])
        y = state[:, 1] + dt * (s * v[:, 0] + c * v[:, 1])
        yaw = state[:, 2] + dt * v[:, 2]
        return torch.cat([x[:, None], y[:, None], yaw[:, None], integ, state[:, 0:2], state[:, 8:9] + dt], dim=1)

    def running_cost(state: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        x, y, yaw, tau = state[:, 0], state[:, 1], state[:, 2], state[:, 8:9]
        ex, ey = x - goal.x, y - goal.y
        exg, eyg = cg * ex + sg * ey, -sg * ex + cg * ey
        cost = cfg.w_x * exg ** 2 + cfg.w_y * eyg ** 2 + cfg.w_yaw * (1.0 - torch.cos(yaw - goal.yaw))
        cost = cost + (u * u * w_acc).sum(dim=1)
        ix = torch.clamp(torch.floor(x * inv + (1.0 - ox * inv)), 0, nx_ + 1)
        iy = torch.clamp(torch.floor(y * inv + (1.0 - oy * inv)), 0, ny_ + 1)
        cost = cost + cfg.w_o * torch.take(grid, (ix * (ny_ + 2) + iy).long())
        h1 = (x[:, None] - (pxn + vxp * tau)) ** 2 + (y[:, None] - (pyn + vyp * tau)) ** 2 - r2
        t0 = tau - dt
        h0 = (state[:, 6, None] - (pxn + vxp * t0)) ** 2 + (state[:, 7, None] - (pyn + vyp * t0)) ** 2 - r2
        return cost + cfg.w_cbf * torch.clamp(g * h0 - h1, min=0.0).sum(dim=1)

    sigma = torch.diag(torch.tensor(cfg.noise_sigma, dtype=f32) ** 2).to(device)
    mppi = MPPI(dynamics, running_cost, nx=9, noise_sigma=sigma, num_samples=cfg.samples, horizon=t_h,
                device=device, lambda_=cfg.temperature, u_min=-a_max, u_max=a_max)
    v0 = limits.clamp_velocity(np.array([robot.vx, robot.vy, robot.wz]))
    state = torch.tensor([robot.x, robot.y, robot.yaw, *v0, robot.x, robot.y, 0.0], dtype=f32, device=device)
    return mppi, state


def check_identical(cfg: MPPIConfig, limits: MotionLimits, device: torch.device) -> float:
    """Largest relative difference of the two implementations' costs on the same samples."""
    robot, goal, tracks, costmap = problem()
    ours = MPPICBF(replace(cfg, device=str(device)), limits)
    gen = torch.Generator().manual_seed(7)
    u_before = (torch.randn((3, cfg.horizon), generator=gen) * 0.5).to(device)
    ours.U.copy_(u_before)
    ours.command(robot, goal, tracks, costmap)  # first call: v0 = measured, no shift
    a = ours._last[0].permute(1, 2, 0).contiguous()  # (K, T, 3) as pytorch_mppi holds them
    our_cost = ours._last[1].double().cpu() + ours._cost_offset()  # constants left out of the sums
    mppi, state = make_pytorch_mppi(cfg, limits, robot, goal, tracks, costmap, device)
    mppi.U = u_before.T.contiguous()
    mppi.state = state
    with torch.inference_mode():
        rollout_cost, _, _ = mppi._compute_rollout_costs(a)
        noise = a - mppi.U
        theirs = rollout_cost + torch.sum(mppi.U * mppi._compute_action_cost(noise), dim=(1, 2))
    theirs = theirs.double().cpu()
    return float(torch.max(torch.abs(theirs - our_cost) / torch.clamp(torch.abs(theirs), min=1.0)))


def time_calls(fn: Callable[[int], None], n: int, sync: Callable[[], None]) -> list[float]:
    out = []
    for i in range(n):
        t0 = time.perf_counter()
        fn(i)
        sync()
        out.append((time.perf_counter() - t0) * 1e3)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, nargs="+", default=[1000, 4000])
    ap.add_argument("--horizon", type=int, default=30)
    ap.add_argument("--dt", type=float, default=0.1)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default="cpu", help="cpu or cuda")
    ap.add_argument("--rounds", type=int, default=30, help="interleaved rounds")
    ap.add_argument("--calls", type=int, default=5, help="timed calls per controller per round")
    ap.add_argument("--no-compiled", action="store_true", help="skip pytorch_mppi's torch.compile variant")
    ap.add_argument("--no-peer", action="store_true", help="time only this controller")
    ap.add_argument("--ours-compiled", action="store_true",
                    help="also time this controller with config.compile=True (opt-in torch.compile)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        device = resolve_device(args.device)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.no_peer:
        peer = False
    else:
        try:
            import pytorch_mppi  # noqa: F401
            peer = True
        except ImportError:
            print("pytorch_mppi is not installed (pip install '.[bench]'); timing this controller only")
            peer = False
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    limits = MotionLimits()
    print(f"torch {torch.__version__}, device {device}, threads {torch.get_num_threads()}, "
          f"T={args.horizon}, dt={args.dt}, rounds {args.rounds} x {args.calls} calls")
    summary: list[str] = []
    for k in args.samples:
        cfg = MPPIConfig(samples=k, horizon=args.horizon, dt=args.dt, device=str(device))
        robot, goal, tracks, costmap = problem()
        if peer:
            print(f"K={k}: cost agreement with pytorch_mppi on identical samples: "
                  f"max rel diff {check_identical(cfg, limits, device):.2e}")
        ours = MPPICBF(cfg, limits)

        def run_ours(i: int, ours=ours, robot=robot, goal=goal, tracks=tracks, costmap=costmap) -> None:
            ours.command(replace(robot, t=robot.t + 0.1 * i), goal, tracks, costmap)

        runners: dict[str, Callable[[int], None]] = {"bt_companion": run_ours}
        if args.ours_compiled:
            ours_c = MPPICBF(replace(cfg, compile=True), limits)
            print(f"K={k}: bt_companion compile (warm_up) took {ours_c.warm_up():.1f} s")

            def run_ours_c(i: int, c=ours_c, robot=robot, goal=goal, tracks=tracks, costmap=costmap) -> None:
                c.command(replace(robot, t=robot.t + 0.1 * i), goal, tracks, costmap)

            runners["bt_companion compiled"] = run_ours_c
        if peer:
            eager, state = make_pytorch_mppi(cfg, limits, robot, goal, tracks, costmap, device)

            def run_eager(i: int, m=eager, s=state) -> None:
                with torch.inference_mode():
                    m.command(s)

            runners["pytorch_mppi eager"] = run_eager
            if not args.no_compiled:
                comp, cstate = make_pytorch_mppi(cfg, limits, robot, goal, tracks, costmap, device)
                comp.compile()
                t0 = time.perf_counter()
                for _ in range(3):
                    with torch.inference_mode():
                        comp.command(cstate)
                sync()
                print(f"K={k}: pytorch_mppi compile + 3 warm-up calls took {time.perf_counter() - t0:.1f} s")

                def run_comp(i: int, m=comp, s=cstate) -> None:
                    with torch.inference_mode():
                        m.command(s)

                runners["pytorch_mppi compiled"] = run_comp
        for fn in runners.values():  # warm-up
            time_calls(fn, 3, sync)
        times: dict[str, list[float]] = {name: [] for name in runners}
        round_medians: dict[str, list[float]] = {name: [] for name in runners}
        for _ in range(args.rounds):
            for name, fn in runners.items():
                ts = time_calls(fn, args.calls, sync)
                times[name].extend(ts)
                round_medians[name].append(statistics.median(ts))
        med = {name: statistics.median(ts) for name, ts in times.items()}
        best = {name: min(rm) for name, rm in round_medians.items()}
        for name, ts in times.items():
            rm = round_medians[name]
            print(f"K={k:6d} {name:24s} median {med[name]:8.3f} ms  p90 {np.percentile(ts, 90):8.3f} ms  "
                  f"round medians {min(rm):.3f}..{statistics.median(rm):.3f}..{max(rm):.3f} ms")
        for name in runners:
            if not name.startswith("pytorch_mppi"):
                continue
            # paired: each round's ratio compares calls made seconds apart, under the same load
            paired = statistics.median(
                p / o for p, o in zip(round_medians[name], round_medians["bt_companion"], strict=True)
            )
            summary.append(f"K={k}: pytorch_mppi {name.split()[-1]} / bt_companion = "
                           f"{med[name] / med['bt_companion']:.2f}x (medians), {paired:.2f}x (paired rounds), "
                           f"{best[name] / best['bt_companion']:.2f}x (best rounds)")
        for name in [n for n in runners if n.startswith("bt_companion")][::-1]:
            summary.insert(0, f"K={k}: {name} median {med[name]:.3f} ms, best round {best[name]:.3f} ms")
        if "bt_companion compiled" in runners:
            summary.append(f"K={k}: bt_companion eager / bt_companion compiled = "
                           f"{med['bt_companion'] / med['bt_companion compiled']:.2f}x (medians)")
    for line in summary:
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
