"""CUDA check for the MPPI-CBF controller: same results as the CPU within float32, and timings.

Run on a machine with a CUDA GPU (it exits with status 2 and one line when there is none):

    .venv/bin/python benchmarks/gpu_check_mppi.py                    # check + time K up to 16384
    .venv/bin/python benchmarks/gpu_check_mppi.py --peer             # also pytorch_mppi eager on CUDA

The check builds a CPU and a CUDA controller with the same seed (the noise pool is drawn
on the CPU and copied, so both see the same samples), gives them the same scenes for a
few ticks, and compares per tick the sampled costs, the updated nominal sequence and the
command sent. They are compared tick by tick from the same inputs rather than over a
closed loop, because a closed loop amplifies float32 rounding into different paths.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_mppi import problem

from bt_companion.control.mppi import MPPICBF, MPPIConfig


def compare(samples: int, ticks: int, cost_rtol: float, cmd_atol: float) -> tuple[bool, str]:
    """Run CPU and CUDA side by side from identical inputs; report the worst differences."""
    robot, goal, tracks, costmap = problem()
    cfg = MPPIConfig(samples=samples, seed=11)
    cpu, gpu = MPPICBF(replace(cfg, device="cpu")), MPPICBF(replace(cfg, device="cuda"))
    worst_cost = worst_u = worst_cmd = 0.0
    shield_same = True
    for i in range(ticks):
        r = replace(robot, t=0.1 * i, x=robot.x + 0.08 * i)
        a = cpu.command(r, goal, tracks, costmap)
        b = gpu.command(r, goal, tracks, costmap)
        ca, cb = cpu._last[1].double(), gpu._last[1].double().cpu()
        worst_cost = max(worst_cost, float(torch.max(torch.abs(ca - cb) / torch.clamp(ca.abs(), min=1.0))))
        worst_u = max(worst_u, float(torch.max(torch.abs(cpu.U - gpu.U.cpu()))))
        va = np.array([a.command.vx, a.command.vy, a.command.wz])
        vb = np.array([b.command.vx, b.command.vy, b.command.wz])
        worst_cmd = max(worst_cmd, float(np.max(np.abs(va - vb))))
        shield_same &= a.shield_active == b.shield_active
        # keep both warm starts identical so the next tick compares like with like
        gpu.U.copy_(cpu.U.to(gpu.U.device))
        gpu._v_prev = cpu.previous_command
    ok = worst_cost <= cost_rtol and worst_cmd <= cmd_atol and shield_same
    return ok, (f"K={samples}: max rel cost diff {worst_cost:.2e} (tol {cost_rtol:.0e}), max |dU| {worst_u:.2e}, "
                f"max |d command| {worst_cmd:.2e} (tol {cmd_atol:.0e}), shield decisions equal: {shield_same}")


def time_device(samples: int, device: str, calls: int) -> float:
    robot, goal, tracks, costmap = problem()
    ctl = MPPICBF(MPPIConfig(samples=samples, device=device))
    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    for i in range(5):
        ctl.command(replace(robot, t=0.1 * i), goal, tracks, costmap)
    sync()
    ts = []
    for i in range(calls):
        t0 = time.perf_counter()
        ctl.command(replace(robot, t=0.1 * (i + 5)), goal, tracks, costmap)
        sync()
        ts.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(ts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, nargs="+", default=[1000, 4000, 16384])
    ap.add_argument("--threads", type=int, default=2, help="CPU threads for the CPU side")
    ap.add_argument("--calls", type=int, default=50)
    ap.add_argument("--ticks", type=int, default=8, help="ticks compared CPU vs CUDA")
    ap.add_argument("--peer", action="store_true", help="also run bench_mppi on CUDA (pytorch_mppi eager)")
    args = ap.parse_args(argv)
    if not torch.cuda.is_available():
        print(f"error: CUDA is not available (torch {torch.__version__}); nothing to check", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, GPU {torch.cuda.get_device_name(0)}, CPU threads {args.threads}")
    all_ok = True
    for k in args.samples:
        ok, line = compare(k, args.ticks, cost_rtol=1e-4, cmd_atol=1e-4)
        all_ok &= ok
        print(("PASS " if ok else "FAIL ") + line)
    for k in args.samples:
        gpu_ms = time_device(k, "cuda", args.calls)
        cpu_ms = time_device(k, "cpu", max(10, args.calls // 5))
        print(f"K={k:6d}: median ms a command: cuda {gpu_ms:.3f}, cpu ({args.threads} threads) {cpu_ms:.3f}")
    if args.peer:
        import bench_mppi

        bench_mppi.main(["--device", "cuda", "--samples", *map(str, args.samples), "--no-compiled",
                         "--threads", str(args.threads)])
    print("CUDA matches CPU within float32 tolerance" if all_ok else "CUDA results DIFFER from CPU")
    return 0 if all_ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
