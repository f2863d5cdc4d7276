"""``--record DIR``: trajectories (CSV), a top-down summary plot (PNG) and a video (MP4).

The recorder listens to the simulation at its 10 Hz sensor times and keeps the ground truth
(robot and people poses, presence, true group), the believed group the runner reads from
the tree, and in lidar mode a subsample of each scan's non-ground points. ``write()`` then
produces, in DIR:
- ``trajectories.csv``: ``t,kind,id,x,y,yaw,present,group,companion,believed`` (world frame;
  ``kind`` is robot or person; ``believed`` is 1/0 when the tree wrote ``/group``, empty otherwise);
- ``plot.png``: the motion figure: each person's path coloured by their true group at the
  time, dots with times every 5 s, the robot's path and footprints, obstacles, a legend and
  the episode's key metrics;
- ``video.mp4``: the episode rendered top-down at 10 frames per sim second (real time), a
  26 m x 14 m window following the robot, with 3 s trails and IDs of the truth and, with
  it, what the robot believed at that instant (``render.Beliefs``): the scan's non-ground
  returns (lidar mode), the tracks with their IDs, the believed group's hull, the
  interaction-space grid (free, unsafe, blocked, the chosen cell) and the MPPI predicted
  path; a legend under the status line names the layers the tree produced;
- ``metrics.json``: the episode's result.

The beliefs are read from the tree's blackboard after every tick (``note_tree``, a post-tick
hook of the runtime): ``/tracks``, ``/group``, ``/space``, ``/cell``, ``/goal`` and
``/best_trajectory``, each drawn only when present, of the expected type and stamped within
``FRESH_S`` of the tick (a branch that stopped running leaves its last values on the
blackboard; they are not what the robot believes now). A tree that writes none of them
(a baseline) gets the truth only; one that writes ``/group`` but never ``/tracks`` gets green
rings around the true people the runner matched its group to. They are in odom, mapped to the world with the robot's
true world-to-odom map at the tick, so odometry drift shows as beliefs sliding off the
truth. A tick's beliefs go with the frame of the same instant (the scan they were made from).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from bt_companion.errors import UserError
from bt_companion.model import Cell, Goal, Group, Track
from bt_companion.sim.render import (
    ROBOT_COLOUR,
    Beliefs,
    SpaceLayer,
    TopDown,
    draw_beliefs_over,
    draw_beliefs_under,
    legend_strip,
    person_colour,
    put_lines,
)
from bt_companion.sim.scenario import COMPANION
from bt_companion.sim.simulation import Simulation
from bt_companion.space import InteractionSpace

if TYPE_CHECKING:
    from bt_companion.tree.runtime import Runtime

MARK_EVERY_S = 5.0
MAX_SCAN_POINTS = 2500
VIDEO_PX_PER_M = 40.0
VIDEO_WINDOW_M = (26.0, 14.0)  # the video follows the robot with this window
FRESH_S = 0.5  # a belief stamped longer than this before the tick is left over, not current
BELIEF_KEYS = {"tracks": "/tracks", "group": "/group", "space": "/space", "cell": "/cell", "goal": "/goal",
               "path": "/best_trajectory"}


def beliefs_from_tree(values: Mapping[str, Any], rot: np.ndarray, trans: np.ndarray, t: float) -> Beliefs:
    """The tree's blackboard values (``BELIEF_KEYS`` names -> values, in odom) as world-frame ``Beliefs``.

    ``rot``, ``trans``: the world-to-odom map (``Robot.world_to_odom``); ``t``: the tick's time,
    against which stale values are dropped (see the module doc). Values of another type than
    the companion tree's are skipped, so any tree can be recorded.
    """
    def world(xy: Any) -> np.ndarray:
        return (np.asarray(xy, dtype=float).reshape(-1, 2) - trans) @ rot  # odom = rot @ world + trans

    def fresh(stamp: float) -> bool:
        return abs(t - stamp) <= FRESH_S

    dyaw = math.atan2(rot[1, 0], rot[0, 0])  # odom yaw - world yaw
    raw = values.get("tracks")
    tracks = tuple(tr for tr in raw if isinstance(tr, Track)) if isinstance(raw, tuple) else None
    if tracks and not any(fresh(tr.t) for tr in tracks):
        tracks = None
    track_rows = None
    if tracks is not None:
        xy = world([tr.position for tr in tracks])
        v = np.array([tr.velocity for tr in tracks], dtype=float).reshape(-1, 2) @ rot
        track_rows = np.column_stack([np.array([tr.id for tr in tracks], dtype=float), xy, v]).reshape(-1, 5)
    group = values.get("group")
    members = None
    if isinstance(group, Group) and fresh(group.t) and tracks is not None:
        members = world([tr.position for tr in tracks if tr.id in group.members])
    goal = values.get("goal")
    goal_xy = None
    if isinstance(goal, Goal) and fresh(goal.t):
        gx, gy = world([goal.x, goal.y])[0]
        goal_xy = (float(gx), float(gy))
    space = values.get("space")
    layer = None
    if isinstance(space, InteractionSpace) and fresh(space.t):
        cell = values.get("cell")
        chosen = None
        if isinstance(cell, Cell) and (goal_xy is not None or goal is None):  # a stale goal: a stale cell
            cx, cy = world([cell.x, cell.y])[0]
            chosen = (float(cx), float(cy))
        layer = SpaceLayer(centres=world(space.centres).reshape(space.centres.shape), yaw=space.yaw - dyaw,
                           delta_m=space.params.delta_m, unsafe=space.unsafe.copy(), blocked=space.blocked.copy(),
                           chosen=chosen)
    path = values.get("path")
    path_xy = None
    if isinstance(path, np.ndarray) and path.ndim == 2 and path.shape[0] >= 2 and path.shape[1] >= 2:
        path_xy = world(path[:, :2])  # a copy: the controller may reuse its buffer
    return Beliefs(tracks=track_rows, group=members, space=layer, path=path_xy, goal=goal_xy)


@dataclass
class _Frame:
    t: float
    robot: tuple[float, float, float]
    pos: np.ndarray
    yaw: np.ndarray
    present: np.ndarray
    companion: np.ndarray
    groups: tuple[str | None, ...]
    believed: frozenset[int] | None
    scan_xy: np.ndarray | None
    contacts: frozenset[str]
    beliefs: Beliefs | None = None


class Recorder:
    """Collects an episode's frames from the simulation; ``write(result)`` renders the files."""

    def __init__(self, sim: Simulation, out_dir: Path) -> None:
        self.sim = sim
        self.out_dir = out_dir
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"cannot create record directory {out_dir}: {exc.strerror}") from None
        self.frames: list[_Frame] = []
        self._believed: frozenset[int] | None = None
        self._beliefs: Beliefs | None = None
        self._rng = np.random.default_rng(0)
        sim.listeners.append(self._on_sample)
        self._on_sample(sim)  # the state at t = 0, before the first step

    def note_belief(self, t: float, believed: frozenset[int] | None) -> None:
        self._believed = believed

    def note_tree(self, rt: Runtime) -> None:
        """Post-tick hook: keep what the tree believes now (see the module doc) for the video."""
        rot, trans = self.sim.robot.world_to_odom()
        beliefs = beliefs_from_tree({name: rt.blackboard_get(key) for name, key in BELIEF_KEYS.items()},
                                    rot, trans, self.sim.t)
        self._beliefs = beliefs if beliefs.layers() else None
        if self.frames and abs(self.frames[-1].t - self.sim.t) < 1e-9:
            self.frames[-1].beliefs = self._beliefs  # the frame of this instant: the scan this tick used

    def _on_sample(self, sim: Simulation) -> None:
        if self.frames and abs(self.frames[-1].t - sim.t) < 1e-9:
            return
        pp = sim.people
        scan_xy = None
        if sim.points is not None and sim.points_t is not None and abs(sim.points_t - sim.t) < 1e-9:
            pts = sim.points
            ext = sim.config.extrinsic
            keep = pts[:, 2] > -(ext.z - 0.15)  # drop ground returns (the plot is about people and walls)
            pts = pts[keep]
            if len(pts) > MAX_SCAN_POINTS:
                pts = pts[self._rng.choice(len(pts), MAX_SCAN_POINTS, replace=False)]
            yaw = sim.robot.yaw + ext.yaw
            c, s = math.cos(yaw), math.sin(yaw)
            sx = sim.robot.x + math.cos(sim.robot.yaw) * ext.x - math.sin(sim.robot.yaw) * ext.y
            sy = sim.robot.y + math.sin(sim.robot.yaw) * ext.x + math.cos(sim.robot.yaw) * ext.y
            scan_xy = np.stack([sx + c * pts[:, 0] - s * pts[:, 1], sy + s * pts[:, 0] + c * pts[:, 1]], axis=1)
        groups = tuple(sim.truth_group[pid] for pid in sim.ids)
        self.frames.append(_Frame(
            t=sim.t, robot=(sim.robot.x, sim.robot.y, sim.robot.yaw), pos=pp.pos.copy(), yaw=pp.yaw.copy(),
            present=pp.present.copy(), companion=np.array([g == COMPANION for g in groups]), groups=groups,
            believed=self._believed, scan_xy=scan_xy, contacts=frozenset(sim.contacts), beliefs=self._beliefs))

    # ------------------------------------------------------------------ output

    def write(self, result: dict[str, Any]) -> Path:
        """Write CSV, PNG, MP4 and metrics.json; returns the directory."""
        self._write_csv(self.out_dir / "trajectories.csv")
        cv2.imwrite(str(self.out_dir / "plot.png"), self.plot(result))
        self._write_video(self.out_dir / "video.mp4")
        (self.out_dir / "metrics.json").write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
        return self.out_dir

    def _write_csv(self, path: Path) -> None:
        with path.open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(["t", "kind", "id", "x", "y", "yaw", "present", "group", "companion", "believed"])
            for f in self.frames:
                w.writerow([f"{f.t:.2f}", "robot", "", f"{f.robot[0]:.3f}", f"{f.robot[1]:.3f}", f"{f.robot[2]:.3f}",
                            1, "", "", ""])
                for i, pid in enumerate(self.sim.ids):
                    believed = "" if f.believed is None else int(pid in f.believed)
                    w.writerow([f"{f.t:.2f}", "person", pid, f"{f.pos[i, 0]:.3f}", f"{f.pos[i, 1]:.3f}",
                                f"{f.yaw[i]:.3f}", int(f.present[i]), f.groups[i] or "", int(f.companion[i]),
                                believed])

    def plot(self, result: dict[str, Any]) -> np.ndarray:
        """The motion figure (see module doc) as a BGR image."""
        sc = self.sim.scenario
        x0, x1, _, _ = sc.bounds
        td = TopDown(sc, px_per_m=min(40.0, 1800.0 / (x1 - x0)), header_px=60)
        img = td.background()
        ids = self.sim.ids
        times = np.array([f.t for f in self.frames])
        marks = [int(np.argmin(np.abs(times - tm))) for tm in np.arange(0.0, times[-1] + 1e-9, MARK_EVERY_S)]
        for i, pid in enumerate(ids):
            # split the path into runs of equal (present, companion) state, each drawn in its colour
            run: list[np.ndarray] = []
            state: tuple[bool, bool] | None = None
            for f in self.frames:
                st = (bool(f.present[i]), bool(f.companion[i]))
                if st != state and run and state is not None:  # a non-empty run has a state
                    if state[0]:
                        td.polyline(img, np.array(run), person_colour(i, state[1]), 2)
                    run = run[-1:] if st[0] and state[0] else []
                state = st
                if st[0]:
                    run.append(f.pos[i])
            if run and state is not None and state[0]:
                td.polyline(img, np.array(run), person_colour(i, state[1]), 2)
            for k in marks:
                f = self.frames[k]
                if f.present[i]:
                    c = td.px([f.pos[i]])[0]
                    cv2.circle(img, tuple(c), 4, person_colour(i, bool(f.companion[i])), -1, cv2.LINE_AA)
            first = next((f for f in self.frames if f.present[i]), None)
            last = next((f for f in reversed(self.frames) if f.present[i]), None)
            for end in (first, last):
                if end is not None:
                    td.person(img, end.pos[i, 0], end.pos[i, 1], end.yaw[i], person_colour(i, bool(end.companion[i])),
                              str(pid), radius_m=float(self.sim.people.radius_m[i]))
        robot_xy = np.array([f.robot[:2] for f in self.frames])
        td.polyline(img, robot_xy, ROBOT_COLOUR, 2)
        for k in marks:
            f = self.frames[k]
            td.robot(img, *f.robot, thickness=1)
            c = td.px([f.robot[:2]])[0]
            cv2.putText(img, f"{f.t:.0f}s", (int(c[0]) - 8, int(c[1]) + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                        (20, 20, 160), 1, cv2.LINE_AA)
        for f in self.frames:
            if f.contacts:
                c = td.px([f.robot[:2]])[0]
                cv2.drawMarker(img, tuple(c), (0, 0, 255), cv2.MARKER_TILTED_CROSS, 12, 2)
        title = (f"{sc.name}  seed {self.sim.seed}  tree {result.get('tree')}  perception "
                 f"{result.get('perception')}  |  success {result.get('success')}  collision "
                 f"{result.get('collision')}  CD {result.get('comfortable_distance_m')} m  lag_max "
                 f"{result.get('lag_max_s')} s")
        put_lines(img, [(title, (20, 20, 20)),
                        ("companion members: blue/teal/violet   others (passers-by, after leaving): orange/brown"
                         "   robot: red   dots every 5 s   x: contact", (90, 90, 90))], 10, 22)
        return img

    def _write_video(self, path: Path) -> None:
        """Render at 40 px/m and crop a 26 m x 14 m window that follows the robot."""
        sc = self.sim.scenario
        td = TopDown(sc, px_per_m=VIDEO_PX_PER_M)
        bg = td.background()
        win_w = min(td.w, int(VIDEO_WINDOW_M[0] * td.s)) // 2 * 2
        win_h = min(td.h, int(VIDEO_WINDOW_M[1] * td.s)) // 2 * 2
        layers: frozenset[str] = frozenset().union(*(f.beliefs.layers() for f in self.frames if f.beliefs))
        if any(f.scan_xy is not None for f in self.frames):
            layers |= {"points"}
        legend = legend_strip(win_w, layers)
        status_h = 26
        header = status_h + legend.shape[0]
        fps = self.sim.config.lidar.rate_hz
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), fps, (win_w, win_h + header))
        if not writer.isOpened():
            raise UserError(f"cannot open a video writer for {path} (OpenCV without an MP4 encoder?)")
        trail = int(3.0 * fps)
        try:
            for k, f in enumerate(self.frames):
                img = bg.copy()
                beliefs = f.beliefs or Beliefs()
                if f.scan_xy is not None and len(f.scan_xy):
                    beliefs = replace(beliefs, points=f.scan_xy)
                draw_beliefs_under(td, img, beliefs)
                past = self.frames[max(0, k - trail):k + 1]
                for i, pid in enumerate(self.sim.ids):
                    if not f.present[i]:
                        continue
                    colour = person_colour(i, bool(f.companion[i]))
                    td.polyline(img, np.array([p.pos[i] for p in past if p.present[i]]), colour, 2)
                    td.person(img, f.pos[i, 0], f.pos[i, 1], f.yaw[i], colour, str(pid),
                              radius_m=float(self.sim.people.radius_m[i]))
                    if "tracks" not in layers and f.believed is not None and pid in f.believed:
                        c = td.px([f.pos[i]])[0]  # no tracks to hull the group round: ring the true people
                        cv2.circle(img, tuple(c), int(0.45 * td.s), (0, 180, 0), 2, cv2.LINE_AA)
                draw_beliefs_over(td, img, beliefs)
                td.polyline(img, np.array([p.robot[:2] for p in past]), ROBOT_COLOUR, 2)
                td.robot(img, *f.robot)
                cu, cv = td.px([f.robot[:2]])[0]
                u0 = int(np.clip(cu - win_w // 2, 0, td.w - win_w))
                v0 = int(np.clip(cv - win_h // 2, 0, td.h - win_h))
                frame = np.full((win_h + header, win_w, 3), 255, dtype=np.uint8)
                frame[status_h:header] = legend
                frame[header:] = img[v0:v0 + win_h, u0:u0 + win_w]
                status = f"{sc.name}  seed {self.sim.seed}  t = {f.t:5.1f} s" + (
                    "   CONTACT: " + ", ".join(sorted(f.contacts)) if f.contacts else "")
                cv2.putText(frame, status, (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.55,
                            (0, 0, 200) if f.contacts else (20, 20, 20), 1, cv2.LINE_AA)
                writer.write(frame)
        finally:
            writer.release()
