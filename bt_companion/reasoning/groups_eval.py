"""Scoring the geometric reasoner's scene partition on ETH/UCY annotations (``eval-groups``).

Why windows: the reasoner sees a few seconds of trajectory at a time on the robot, so the
evaluation cuts each sequence into windows of the same length (3.2 s = 8 annotations by
default, stepped by 1.6 s) and asks for a partition of the people present in each one.
A person is present in a window if they have at least one annotation in it. The truth for
a window is the ``groups.txt`` grouping restricted to the people present; whoever is on no
line (or the only member of their group present) is a singleton there.

Each window becomes a :class:`~bt_companion.model.Scene` whose tracks carry the window's
observations as their history, exactly what the tracker hands the reasoner on the robot,
so the same ``partition()`` code is scored. ETH/UCY has no robot; the scene's robot is a
stationary placeholder at the origin, which ``partition()`` never reads.

A track's current velocity is the backward difference of its last two observations in the
window's history (zero with a single observation, as a tracker's fresh track has), never
obsmat's ``vx vy`` columns: those are central differences (forward at a track's first
frame), so at a window's last frame they would read the position 0.4 s after the window.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from bt_companion.model import RobotState, Scene, Track
from bt_companion.reasoning.ethucy import Obsmat
from bt_companion.reasoning.gmitre import GroupScore, score_window


@dataclass(frozen=True)
class Window:
    """One evaluation window: inclusive annotated frame range and the scene built from it."""

    start_frame: int
    end_frame: int
    scene: Scene


def iter_windows(
    obs: Obsmat, window_s: float = 3.2, stride_s: float = 1.6, history_s: float | None = None
) -> Iterator[Window]:
    """Cut a sequence into windows of ``window_s`` stepped by ``stride_s`` (both in seconds).

    Lengths are rounded to whole annotation periods (at least one). Windows with nobody in
    them are skipped. Time in the scenes is ``frame * seconds_per_frame``. The people of a
    window are those annotated in it; their track histories reach back ``history_s`` from the
    window's end (default: the window itself), never forward, as a tracker's would.
    """
    if window_s <= 0 or stride_s <= 0:
        raise ValueError("window and stride must be positive")
    period = obs.frame_step * obs.seconds_per_frame
    n_win = max(1, round(window_s / period))
    n_stride = max(1, round(stride_s / period))
    span = n_win * obs.frame_step
    first, last = int(obs.frames.min()), int(obs.frames.max())
    spf = obs.seconds_per_frame
    step = n_stride * obs.frame_step
    start = first
    # Rows are sorted by frame, so each window is a contiguous slice. The loop visits only
    # windows with someone in them: after an empty one it jumps to the first window (on the
    # same grid of starts) that reaches the next annotated frame, so a gap in the frame
    # numbers (a file that jumps from frame 2 to 2^31) costs nothing.
    while start <= last:
        lo = int(np.searchsorted(obs.frames, start, side="left"))
        hi = int(np.searchsorted(obs.frames, start + span, side="left"))
        if hi == lo:
            if lo >= len(obs.frames):
                break
            nxt = int(obs.frames[lo])  # the first frame at or after start, outside this window
            start += max(1, -(-(nxt - span + 1 - start) // step)) * step
            continue
        if hi > lo:
            end = start + span - obs.frame_step
            people = np.unique(obs.ids[lo:hi])
            if history_s is not None and history_s > window_s:
                back = max(n_win, round(history_s / period)) * obs.frame_step
                lo_h = int(np.searchsorted(obs.frames, start + span - back, side="left"))
                sel = lo_h + np.flatnonzero(np.isin(obs.ids[lo_h:hi], people))
            else:
                sel = np.arange(lo, hi)
            yield Window(start, end, _scene(obs, sel, end * spf))
        start += step


def causal_velocity(hist: np.ndarray) -> np.ndarray:
    """Velocity at the last row of a ``(t, x, y)`` history from that row and the one before.

    Zero for a single observation: nothing later than the window's end may be read, and a
    person seen once has no observed motion yet.
    """
    if len(hist) < 2:
        return np.zeros(2)
    dt = hist[-1, 0] - hist[-2, 0]
    return (hist[-1, 1:3] - hist[-2, 1:3]) / dt if dt > 0 else np.zeros(2)


def _scene(obs: Obsmat, sel: np.ndarray, t_end: float) -> Scene:
    frames = obs.frames[sel]
    ids = obs.ids[sel]
    xy = obs.xy[sel]
    spf = obs.seconds_per_frame
    tracks = []
    for pid in np.unique(ids).tolist():
        m = ids == pid
        t = frames[m] * spf
        hist = np.column_stack([t, xy[m]])
        v = causal_velocity(hist)
        tracks.append(
            Track(
                id=int(pid),
                t=float(t[-1]),
                x=float(hist[-1, 1]),
                y=float(hist[-1, 2]),
                vx=float(v[0]),
                vy=float(v[1]),
                history=hist,
            )
        )
    robot = RobotState(t=t_end, x=0.0, y=0.0, yaw=0.0)
    return Scene(t=t_end, robot=robot, tracks=tuple(tracks))


def truth_partition(people: list[int], groups: list[frozenset[int]]) -> list[frozenset[int]]:
    """The annotated grouping restricted to ``people``; everyone else is a singleton."""
    label = {i: k for k, g in enumerate(groups) for i in g}
    parts: dict[object, set[int]] = {}
    for i in people:
        parts.setdefault(label.get(i, ("alone", i)), set()).add(i)
    return [frozenset(p) for p in parts.values()]


@dataclass(frozen=True)
class WindowResult:
    """A window's predicted partition, for the predictions CSV."""

    start_frame: int
    end_frame: int
    predicted: list[frozenset[int]]


@dataclass(frozen=True)
class GroupEval:
    """Scores of a partitioner and of the all-singletons floor over a whole sequence."""

    score: GroupScore
    floor: GroupScore
    windows: list[WindowResult]
    people: int


Partitioner = Callable[[Scene], list[frozenset[int]]]


def evaluate(
    obs: Obsmat,
    groups: list[frozenset[int]],
    partition: Partitioner,
    window_s: float = 3.2,
    stride_s: float = 1.6,
    history_s: float | None = None,
) -> GroupEval:
    """Run ``partition`` on every window and accumulate G-MITRE and exact-group sums.

    Windows are visited in time order and each is asked once, so a partitioner that keeps
    its last answer (the geometric reasoner's hysteresis) sees the sequence as it would
    online: every answer depends only on the windows up to and including the current one.
    """
    total = GroupScore()
    floor = GroupScore()
    results = []
    for w in iter_windows(obs, window_s, stride_s, history_s):
        people = sorted(w.scene.track_ids)
        truth = truth_partition(people, groups)
        pred = partition(w.scene)
        total = total + score_window(truth, pred)
        floor = floor + score_window(truth, [frozenset({i}) for i in people])
        results.append(WindowResult(w.start_frame, w.end_frame, pred))
    return GroupEval(total, floor, results, len(obs.person_ids()))
