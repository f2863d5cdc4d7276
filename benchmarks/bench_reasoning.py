"""Benchmark: what the VLM path costs on the tick, and what preparing a VLM request costs.

1. Rendering: the group picture (5 and 12 people) and the interaction-space picture, and the
   whole request a VLM backend is handed (picture + prompt + PNG), median ms.
2. The tick: a tree with IdentifyGroup and SelectCell on a manual clock, once with the
   offline geometric reasoner and once with a stand-in VLM that takes 3 s per answer (on a
   worker thread; the geometric fallback answers meanwhile). Printed: p50, p95 and max tick
   ms of each, and the ratio of the medians: the slow VLM must cost the tick nothing but
   the fallback it already pays offline.
3. The worker's own overhead: QuestionChannel submit + poll, median microseconds.

    .venv/bin/python benchmarks/bench_reasoning.py [--ticks 300]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import py_trees

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from reasoning_helpers import walking_track

from bt_companion.model import Group, RobotState, Scene
from bt_companion.reasoning import render
from bt_companion.reasoning.base import CellAnswer, GroupAnswer
from bt_companion.reasoning.profiles import ReasonerProfile
from bt_companion.reasoning.service import ReasonerService
from bt_companion.reasoning.vlm import VlmReasoner
from bt_companion.reasoning.worker import QuestionChannel
from bt_companion.space import build_space
from bt_companion.tree.clock import ManualClock
from bt_companion.tree.context import Context
from bt_companion.tree.loader import load_tree
from bt_companion.tree.runtime import Runtime

TREE = """
format: bt_companion/1
main: T
trees:
  T:
    root:
      type: Sequence
      memory: false
      children:
        - type: IdentifyGroup
          params: {reasoner: vlm}
          in: {tracks: "{tracks}", robot: "{robot}", obstacles: "{obstacles}"}
          out: {group: "{group}", source: "{group_source}"}
        - type: SelectCell
          params: {reasoner: vlm}
          in: {space: "{space}", group: "{group}", tracks: "{tracks}", robot: "{robot}", obstacles: "{obstacles}"}
          out: {goal: "{goal}", source: "{cell_source}"}
"""


def crowd(t: float, n: int) -> Scene:
    """n people walking +x in rows of three beside the robot, a wall on the right."""
    x = 1.1 * t
    tracks = tuple(walking_track(i + 1, x - 0.7 * (i // 3), 0.6 + 0.8 * (i % 3), 1.1, 0.0, t) for i in range(n))
    wall = np.array([[x + d, -2.8] for d in np.arange(-6.0, 8.0, 0.1)])
    return Scene(t=t, robot=RobotState(t=t, x=x, y=-1.0, yaw=0.0, vx=1.1), tracks=tracks, obstacles=wall)


def median_ms(fn, n: int) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


class InstantBackend:
    name = "instant"

    def complete(self, request) -> str:
        return '{"reasoning": "r", "members": [1, 2]}' if request.schema_name == "companion_group" else \
            '{"reasoning": "r", "row": 1, "col": 1}'


class SlowVlm:
    name = "slow-3s"

    def __init__(self) -> None:
        self.stop = threading.Event()

    def identify_group(self, scene, previous):
        self.stop.wait(3.0)
        return GroupAnswer(Group(frozenset({1, 2, 3}), scene.t), "", 3.0, self.name, scene.t)

    def select_cell(self, scene, group, space, previous):
        self.stop.wait(3.0)
        return CellAnswer(space.safe_cells()[0], "", 3.0, self.name, scene.t)


def tick_times(slow: SlowVlm | None, ticks: int, n_people: int) -> np.ndarray:
    py_trees.blackboard.Blackboard.clear()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "t.yaml"
        path.write_text(TREE)
        clock = ManualClock(5.0)
        context = Context(io=None, clock=clock, config={})
        if slow is not None:
            prof = ReasonerProfile(name="vlm", backend="openai", deadline_s=4.0, max_age_s=5.0, period_s=1.0)
            context.services["reasoner:vlm"] = ReasonerService(prof, clock, reasoner=slow)
        rt = Runtime(tree=load_tree(path), context=context)
        rt.setup()
        bb = py_trees.blackboard.Blackboard
        out = []
        try:
            for _ in range(ticks):
                scene = crowd(clock.now(), n_people)
                bb.set("/tracks", scene.tracks)
                bb.set("/robot", scene.robot)
                bb.set("/obstacles", scene.obstacles)
                group = bb.get("/group") if bb.exists("/group") else Group(frozenset({1, 2, 3}), scene.t)
                bb.set("/space", build_space(scene, group))
                t0 = time.perf_counter()
                rt.tick_once()
                out.append(time.perf_counter() - t0)
                clock.advance(0.1)
        finally:
            if slow is not None:
                slow.stop.set()
            rt.shutdown()
    return np.array(out) * 1e3


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=300)
    ap.add_argument("--people", type=int, default=12)
    args = ap.parse_args()

    print("== rendering (median ms over 20)")
    for n in (5, 12):
        scene = crowd(10.0, n)
        group = Group(frozenset(range(1, n + 1)), 10.0)
        space = build_space(scene, group)
        g = median_ms(lambda s=scene: render.render_group_image(s), 20)
        sp = median_ms(lambda s=scene, gr=group, spc=space: render.render_space_image(s, gr, spc), 20)
        png = median_ms(lambda s=scene: render.encode_png(render.render_group_image(s)), 20)
        reasoner = VlmReasoner(InstantBackend(), image_px=768)
        req_g = median_ms(lambda s=scene, r=reasoner: r.identify_group(s, None), 20)
        req_c = median_ms(lambda s=scene, gr=group, spc=space, r=reasoner: r.select_cell(s, gr, spc, None), 20)
        print(f"{n:2d} people: group picture {g:6.1f} ms, space picture {sp:6.1f} ms "
              f"({space.n_cols}x{space.n_rows}), group picture + PNG {png:6.1f} ms; "
              f"whole request+parse: group {req_g:6.1f} ms, cell {req_c:6.1f} ms")

    print(f"\n== tick with IdentifyGroup + SelectCell, {args.people} people, {args.ticks} ticks")
    offline = tick_times(None, args.ticks, args.people)
    slow = tick_times(SlowVlm(), args.ticks, args.people)
    for name, t in (("offline geometric", offline), ("3 s VLM + fallback", slow)):
        p50, p95 = np.percentile(t, 50), np.percentile(t, 95)
        print(f"{name:20s} p50 {p50:6.2f} ms  p95 {p95:6.2f} ms  max {t.max():6.2f} ms")

    print("\n== QuestionChannel overhead")
    clock = ManualClock()
    ch = QuestionChannel(lambda t: GroupAnswer(Group(frozenset({1}), t), "", 0.0, "x", t), clock, name="b",
                         deadline_s=1.0, max_age_s=1.0, inline=True)

    def cycle() -> None:
        clock.advance(0.1)
        ch.submit(clock.now())
        ch.poll()

    us = median_ms(cycle, 2000) * 1e3
    print(f"submit + poll (inline, trivial reasoner): {us:.1f} us")
    ratio = np.percentile(slow, 50) / np.percentile(offline, 50)
    print(f"\nratio tick p50 (3 s VLM + fallback) / (offline): {ratio:.2f}")
    print(f"max tick with the 3 s VLM busy: {slow.max():.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
