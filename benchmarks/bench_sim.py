"""Simulator speed: real-time factors (sim seconds per wall second) and the cost of its parts.

Run: ``.venv/bin/python benchmarks/bench_sim.py [--reps 3] [--sim-s 20]``. Prints medians over
``--reps`` runs, each simulating ``--sim-s`` seconds of ``group_size_12`` (12 companions and a
passer-by), and the ratios to the issue's goals:
- LiDAR at 10 Hz, 20k rays a scan: goal >= 3x; 8k rays: goal >= 8x; oracle mode: goal >= 50x.
Each is measured twice: the simulator alone (physics, people, contacts, scans, sensor frames
read at 10 Hz) and a full episode with the ``follow_nearest`` tree (adds the tree's ticks:
in lidar mode the perception helper's detector and tracker, which are not the simulator's).
Also: one social-force step for 12 and 20 people, and one scan (the people's articulated bodies
as posed at t = 8 s) with the closed-form caster and with Bullet's, with and without its ray culling.
Timing numbers belong here, never in tests; the machine is shared, so read medians.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from dataclasses import replace

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from bt_companion.sim.lidar import Lidar, LidarConfig
from bt_companion.sim.runner import run_episode
from bt_companion.sim.scenario import load_scenario, parse_scenario
from bt_companion.sim.simulation import SimConfig, Simulation

SCENARIO = "group_size_12"


def _torch_threads() -> None:
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


def sim_only_rtf(perception: str, points: int, sim_s: float) -> tuple[float, float]:
    """(wall-clock RTF, CPU-time RTF) of the simulator alone; CPU time ignores other processes."""
    sc = load_scenario(SCENARIO)
    with Simulation(sc, seed=0, config=SimConfig(perception=perception, lidar=LidarConfig(points=points))) as sim:
        t0, c0 = time.perf_counter(), time.process_time()
        t = 0.0
        while t < sim_s - 1e-9:
            sim.sensor_frame()  # what ReadSensors does each 10 Hz tick
            t += 0.1
            sim.advance_to(t)
        return sim_s / (time.perf_counter() - t0), sim_s / (time.process_time() - c0)


def episode_rtf(perception: str, points: int, sim_s: float) -> tuple[float, float]:
    """(wall-clock RTF as the episode reports it, CPU-time RTF of the whole call)."""
    c0 = time.process_time()
    r = run_episode(SCENARIO, "follow_nearest", 0, perception, lidar=LidarConfig(points=points), duration_s=sim_s)
    return float(r["real_time_factor"]), sim_s / (time.process_time() - c0)


def people_step_us(n: int, reps: int = 400) -> float:
    """CPU microseconds of one social-force step of n people (median of 5 x reps steps)."""
    rows = "\n".join(
        f"  - {{id: {i + 1}, start: [{1.0 - (i // 3)}, {0.8 * (i % 3) - 0.8}], speed_mps: 1.1, "
        f"path: [[30, {0.8 * (i % 3) - 0.8}]], group: {'companion' if i < n - 2 else 'other'}}}" for i in range(n))
    sc = parse_scenario(f"""\
format: bt_companion.scenario/1
name: bench
duration_s: 30
world: {{bounds_m: {{x: [-8, 40], y: [-8, 8]}}}}
robot: {{start: [0.0, -3.0, 0.0]}}
people:
{rows}
obstacles:
  - {{box: {{center: [15, 4], size: [3, 1]}}}}
  - {{cylinder: {{center: [20, -4], radius: 0.3}}}}
""", "bench.yaml")
    with Simulation(sc, seed=0) as sim:
        sim.advance_to(3.0)
        pp = sim.people
        robot = np.array([sim.robot.x, sim.robot.y])
        samples = []
        for _ in range(5):
            t0 = time.process_time()
            for k in range(reps):
                pp.step(3.0 + k * 0.05, 0.05, robot)
            samples.append((time.process_time() - t0) / reps * 1e6)
        return statistics.median(samples)


def scan_ms(points: int, caster: str, cull: bool = True, reps: int = 15) -> tuple[float, int, int]:
    """Median wall ms of one scan of group_size_12 at t = 8 s, rays Bullet cast, points returned.

    ``caster``: ``analytic`` (the default, closed form; ``cull`` does not apply to it and it casts
    no Bullet ray) or ``bullet`` (the reference, with or without its ray culling).

    The people are scanned as the simulator scans them: each at their heading, with their own
    size and gait phase (articulated bodies, limbs swinging), so the timing is of the real
    bodies, not of standard ones standing still.
    """
    sc = load_scenario(SCENARIO)
    with Simulation(sc, seed=0, config=SimConfig(perception="lidar", lidar=LidarConfig(points=points))) as sim:
        sim.advance_to(8.0)
        pp = sim.people
        present = np.nonzero(pp.present)[0]
        lidar = Lidar(sim.world, replace(sim.lidar.config, caster=caster, cull=cull), np.random.default_rng(0))
        times = []
        n_pts = 0
        for k in range(reps):
            t0 = time.perf_counter()
            pts = lidar.scan(sim.robot.x, sim.robot.y, 0.4, sim.robot.yaw, k, pp.pos[present], pp.yaw[present],
                             bodies=pp.bodies(present))
            times.append(time.perf_counter() - t0)
            n_pts = len(pts)
        return statistics.median(times) * 1e3, lidar.last_cast, n_pts


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--sim-s", type=float, default=20.0)
    args = ap.parse_args(argv)
    _torch_threads()
    print(f"scenario {SCENARIO}: {len(load_scenario(SCENARIO).people)} people; {args.reps} runs of "
          f"{args.sim_s:g} sim-s each; medians. os.cpu_count={os.cpu_count()}, load={os.getloadavg()[0]:.1f}")
    print(f"people step (social force), 12 people: {people_step_us(12):7.1f} us   20 people: "
          f"{people_step_us(20):7.1f} us (CPU time, median)")
    for points in (20000, 8000):
        closed = scan_ms(points, "analytic")
        full = scan_ms(points, "bullet", cull=False)
        cull = scan_ms(points, "bullet", cull=True)
        print(f"scan {points:>5} rays ({closed[2]} points): closed form {closed[0]:6.2f} ms; Bullet all rays cast "
              f"{full[0]:6.2f} ms, culled {cull[0]:6.2f} ms ({cull[1]} rays cast, {cull[2]} points) -> culling "
              f"{full[0] / cull[0]:.2f}x, closed form {cull[0] / closed[0]:.2f}x faster than culled Bullet")
    goals = (("lidar", 20000, 3.0), ("lidar", 8000, 8.0), ("oracle", 20000, 50.0))
    print("real-time factors, wall clock (and per CPU second of this process, which other load does not "
          "change); ratio = wall RTF / goal")
    print(f"{'mode':<8}{'rays':>7}{'goal':>7}{'sim only':>11}{'(cpu)':>9}{'ratio':>7}"
          f"{'episode':>10}{'(cpu)':>9}{'ratio':>7}")
    for perception, points, goal in goals:
        sims = [sim_only_rtf(perception, points, args.sim_s) for _ in range(args.reps)]
        eps = [episode_rtf(perception, points, args.sim_s) for _ in range(args.reps)]
        s, sc = statistics.median(w for w, _ in sims), statistics.median(c for _, c in sims)
        e, ec = statistics.median(w for w, _ in eps), statistics.median(c for _, c in eps)
        rays = points if perception == "lidar" else "-"
        print(f"{perception:<8}{rays:>7}{goal:>6.0f}x{s:>10.1f}x{sc:>8.1f}x{s / goal:>7.2f}"
              f"{e:>9.1f}x{ec:>8.1f}x{e / goal:>7.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
