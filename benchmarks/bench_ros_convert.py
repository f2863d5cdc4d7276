"""Benchmark: PointCloud2 -> (N, 3) float32 (``ros.convert.pointcloud2_to_xyz``) against a numpy structured view.

Target (issue 14): at most 2x the reference, the numpy idiom for the same job:
``structured_to_unstructured(np.frombuffer(data, dtype=<x, y, z at their offsets>))``, which
is what ``sensor_msgs_py.point_cloud2.read_points_numpy`` does. For these clouds (x, y, z
float32 at a common stride) numpy returns a strided *view* of the buffer, no copy: its
0.02-0.03 ms is numpy's own Python-level overhead, whatever the size. It checks nothing and
keeps non-finite points; the converter checks every header field, copies the points out
(a view would keep the message alive and pass its strides on to every later step) and
drops the non-finite ones, and must still be within 2x.

Clouds of 20,000 points: ``xyz`` (point_step 12, what ``bt-companion sim --ros`` publishes),
``xyzi`` (x, y, z, intensity: point_step 16, what most drivers publish), and the same two as
rclpy delivers them (``data`` an ``array.array``) when rclpy is installed. The calls are
interleaved (converter, reference, converter, ...) so that load on the machine falls on
both alike; medians over ``--reps`` calls each. ``before`` is the converter as it was before
issue 14 (one field at a time through a strided byte view and ``.copy().view()``), kept here
for the comparison only and timed in a loop of its own: its large temporaries, freed and
allocated again, would slow whatever ran next.

    .venv/bin/python benchmarks/bench_ros_convert.py [--points 20000] [--reps 2000]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from numpy.lib import recfunctions

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bt_companion.ros.convert import pointcloud2_to_xyz


def _cloud(n: int, with_intensity: bool, rng: np.random.Generator) -> SimpleNamespace:
    """A dense little-endian cloud of ``n`` points (a LiDAR's: a few metres around the sensor)."""
    names = ["x", "y", "z", "intensity"] if with_intensity else ["x", "y", "z"]
    arr = np.zeros(n, dtype=[(name, "<f4") for name in names])
    for name in names:
        arr[name] = rng.uniform(-20.0, 20.0, n)
    fields = [SimpleNamespace(name=name, offset=4 * i, datatype=7, count=1) for i, name in enumerate(names)]
    return SimpleNamespace(height=1, width=n, fields=fields, is_bigendian=False, point_step=arr.itemsize,
                           row_step=arr.itemsize * n, data=arr.tobytes(), is_dense=True)


def _reference(msg: Any) -> np.ndarray:
    """The numpy structured view of the buffer, x, y, z to an (N, 3) float32 array; nothing checked."""
    dtype = np.dtype({"names": ["x", "y", "z"], "formats": ["<f4"] * 3,
                      "offsets": [f.offset for f in msg.fields[:3]], "itemsize": msg.point_step})
    return recfunctions.structured_to_unstructured(np.frombuffer(msg.data, dtype=dtype), dtype=np.float32)


def _before(msg: Any) -> np.ndarray:
    """The converter before issue 14 (header checks left out: they cost microseconds), for comparison."""
    fields = {f.name: f for f in msg.fields}
    n, step, height, width, row_step = msg.width * msg.height, msg.point_step, msg.height, msg.width, msg.row_step
    data = memoryview(msg.data).cast("B") if not isinstance(msg.data, (bytes, bytearray)) else msg.data
    need = (height - 1) * row_step + width * step
    rows = np.lib.stride_tricks.as_strided(np.frombuffer(data, dtype=np.uint8, count=need),
                                           shape=(height, width * step), strides=(row_step, 1), writeable=False)
    raw = rows.reshape(n, step)
    out = np.empty((n, 3), dtype=np.float32)
    for i, name in enumerate(("x", "y", "z")):
        offset = fields[name].offset
        out[:, i] = raw[:, offset:offset + 4].copy().view("<f4").ravel()
    return out[np.isfinite(out).all(axis=1)]


def _medians(fns: dict[str, Callable[[], Any]], reps: int) -> dict[str, float]:
    """Median ms of each function, the calls interleaved; the first 50 rounds warm caches up."""
    times: dict[str, list[float]] = {name: [] for name in fns}
    for k in range(reps + 50):
        for name, fn in fns.items():
            start = time.perf_counter()
            fn()
            if k >= 50:
                times[name].append((time.perf_counter() - start) * 1e3)
    return {name: statistics.median(ts) for name, ts in times.items()}


def _as_rclpy(msg: SimpleNamespace) -> Any | None:
    """The same cloud as an rclpy message (its ``data`` an ``array.array``), or None without rclpy."""
    try:
        from sensor_msgs.msg import PointCloud2, PointField
    except ImportError:
        return None
    out = PointCloud2()
    out.height, out.width, out.point_step, out.row_step = msg.height, msg.width, msg.point_step, msg.row_step
    out.fields = [PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=1) for f in msg.fields]
    out.is_bigendian, out.is_dense, out.data = False, True, msg.data
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=20000, help="points per cloud (default 20000)")
    parser.add_argument("--reps", type=int, default=2000, help="timed calls of each (default 2000)")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"{args.points} points, {args.reps} calls each, load average {load:.1f} on {os.cpu_count()} CPUs")
    cases: list[tuple[str, Any]] = []
    for with_intensity in (False, True):
        msg = _cloud(args.points, with_intensity, rng)
        label = "xyzi" if with_intensity else "xyz"
        cases.append((label, msg))
        rclpy_msg = _as_rclpy(msg)
        if rclpy_msg is not None:
            cases.append((f"{label} (rclpy message)", rclpy_msg))
    worst = 0.0
    for label, msg in cases:
        np.testing.assert_array_equal(pointcloud2_to_xyz(msg), _reference(msg))  # the same points, or no timing
        med = _medians({"converter": lambda m=msg: pointcloud2_to_xyz(m), "reference": lambda m=msg: _reference(m)},
                       args.reps)
        med.update(_medians({"before": lambda m=msg: _before(m)}, max(50, args.reps // 10)))
        ratio = med["converter"] / med["reference"]
        worst = max(worst, ratio)
        print(f"{label:>22}: converter median {med['converter']:.4f} ms, numpy structured view "
              f"{med['reference']:.4f} ms, ratio {ratio:.2f}; before issue 14 {med['before']:.4f} ms")
    print(f"target: converter at most 2x the structured view: {'met' if worst <= 2.0 else 'NOT met'} "
          f"(worst ratio {worst:.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
