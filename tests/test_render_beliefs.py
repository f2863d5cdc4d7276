"""The episode video's belief layers: what the robot believes, drawn where it believes it.

A hand-made belief (tracks, a group, an interaction space with one blocked and one chosen
cell, a path, LiDAR points) is drawn and the expected colours are looked for at the pixels
the world-to-pixel map puts them; absent, stale or foreign blackboard values draw nothing;
and one short LiDAR episode is recorded and its video read back.
"""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from bt_companion.model import Cell, Goal, Group, RobotState, Scene, Track
from bt_companion.sim import render
from bt_companion.sim.recorder import FRESH_S, beliefs_from_tree
from bt_companion.sim.render import Beliefs, TopDown, draw_beliefs, legend_strip
from bt_companion.sim.scenario import load_scenario
from bt_companion.space import SpaceParams, build_space

T = 10.0
PX_PER_M = 40.0
MARGIN_M = 0.6  # TopDown's default margin around the scenario bounds
BLOCKED = (1, 1)  # (row, col): centre (3.5, -2.5)
CHOSEN = (6, 7)  # centre (6.5, 0.0)
IDENTITY = (np.eye(2), np.zeros(2))


def members_scene() -> Scene:
    """Two walking members at (5, +-1) and a passer-by; no obstacles."""
    tracks = (Track(id=1, t=T, x=5.0, y=1.0, vx=1.0, vy=0.0), Track(id=2, t=T, x=5.0, y=-1.0, vx=1.0, vy=0.0),
              Track(id=7, t=T, x=12.0, y=4.0, vx=-1.0, vy=0.0))
    return Scene(t=T, robot=RobotState(t=T, x=0.0, y=-5.0, yaw=0.0), tracks=tracks)


def tree_values() -> dict[str, object]:
    """What the companion tree leaves on its blackboard, by ``recorder.BELIEF_KEYS`` name (odom)."""
    scene = members_scene()
    group = Group(members=frozenset({1, 2}), t=T)
    space = build_space(scene, group, SpaceParams(frame="global"))
    blocked = np.zeros_like(space.blocked)
    blocked[BLOCKED[0] - 1, BLOCKED[1] - 1] = True
    space = replace(space, blocked=blocked, unsafe=space.unsafe | blocked)
    assert space.is_safe(*CHOSEN) and not space.is_safe(*BLOCKED)
    cell = space.cell(*CHOSEN)
    path = np.column_stack([np.linspace(0.0, 4.0, 21), np.full(21, -5.0), np.zeros(21)])
    return {"tracks": scene.tracks, "group": group, "space": space, "cell": cell,
            "goal": Goal(x=cell.x, y=cell.y, t=T), "path": path}


def pixel(xy: tuple[float, float], td: TopDown) -> tuple[int, int]:
    """World metres -> (column, row), written out from the scenario's bounds (not through td.px)."""
    x0, _, _, y1 = td.scenario.bounds
    return round((xy[0] - (x0 - MARGIN_M)) * PX_PER_M), round((y1 + MARGIN_M - xy[1]) * PX_PER_M)


def near(img: np.ndarray, uv: tuple[int, int], colour: tuple[int, int, int], r: int = 2, tol: int = 0) -> bool:
    """Some pixel within ``r`` px of ``uv`` has ``colour`` (each channel within ``tol``)."""
    u, v = uv
    patch = img[v - r:v + r + 1, u - r:u + r + 1].astype(int)
    return bool(np.any(np.all(np.abs(patch - np.array(colour)) <= tol, axis=2)))


def count(img: np.ndarray, colour: tuple[int, int, int], tol: int = 0) -> int:
    return int(np.all(np.abs(img.astype(int) - np.array(colour)) <= tol, axis=2).sum())


@pytest.fixture(scope="module")
def td() -> TopDown:
    return TopDown(load_scenario("s1_baseline"), px_per_m=PX_PER_M)


def test_every_layer_is_drawn_where_the_world_map_puts_it(td):
    b = beliefs_from_tree(tree_values(), *IDENTITY, T)
    assert b.layers() == {"tracks", "group", "space", "path", "goal"}
    points = np.array([[10.0, -5.0], [10.5, -5.0], [11.0, -4.0]])
    img = td.background()
    draw_beliefs(td, img, replace(b, points=points))
    # the grid: free tiles, unsafe tiles round the members, the blocked one crossed, the chosen one outlined
    assert near(img, pixel((3.5, 2.5), td), render.FREE_CELL_COLOUR, r=0)
    assert near(img, pixel((5.5, 1.5), td), render.UNSAFE_CELL_COLOUR, r=1)
    u, v = pixel((3.5, -2.5), td)
    assert near(img, (u, v), render.BLOCKED_MARK_COLOUR, r=0)  # the cross meets at the centre
    assert near(img, (u + 5, v), render.BLOCKED_CELL_COLOUR, r=0)  # off the diagonals: the tile
    assert not near(img, pixel((4.0, -2.5), td), render.BLOCKED_CELL_COLOUR, r=3)  # its neighbour is not blocked
    assert near(img, pixel((6.75, 0.0), td), render.PATH_COLOUR, r=1)  # the chosen cell's edge, 0.25 m out
    assert near(img, pixel((6.5, 0.0), td), render.PATH_COLOUR, r=0)  # the goal's cross
    # tracks: a ring of 0.4 m round each, the passer-by's too
    for x, y in ((5.0, 1.0), (5.0, -1.0), (12.0, 4.0)):
        assert near(img, pixel((x - render.TRACK_RING_M, y), td), render.TRACK_COLOUR, r=1, tol=60)
    # the believed group's hull passes HULL_MARGIN_M above its top member, and not round the passer-by
    assert near(img, pixel((5.0, 1.0 + render.HULL_MARGIN_M), td), render.BELIEVED_COLOUR, r=2, tol=40)
    assert not near(img, pixel((12.0, 4.0 + render.HULL_MARGIN_M), td), render.BELIEVED_COLOUR, r=4, tol=40)
    # the path, end to end, and nowhere up the grid
    for x in (0.5, 2.0, 3.5):
        assert near(img, pixel((x, -5.0), td), render.PATH_COLOUR, r=0)
    assert near(img, pixel((4.0, -5.0), td), render.PATH_COLOUR, r=0)
    for xy in points:
        assert near(img, pixel((xy[0], xy[1]), td), render.POINT_COLOUR, r=1)
    # far from every layer the picture is the map's
    bg = td.background()
    u, v = pixel((30.0, -5.0), td)
    assert np.array_equal(img[v - 20:v + 20, u - 20:u + 20], bg[v - 20:v + 20, u - 20:u + 20])


def test_odom_beliefs_are_mapped_to_the_world():
    """odom = R world + t: a belief in odom lands on its world position, a grid's yaw turns back."""
    dyaw = 0.5
    rot = np.array([[math.cos(dyaw), -math.sin(dyaw)], [math.sin(dyaw), math.cos(dyaw)]])
    trans = np.array([1.0, -2.0])
    values = tree_values()
    world = beliefs_from_tree(values, *IDENTITY, T)

    def odom(xy: np.ndarray) -> np.ndarray:
        return np.asarray(xy, dtype=float).reshape(-1, 2) @ rot.T + trans

    moved = {
        "tracks": tuple(replace(tr, x=float(p[0]), y=float(p[1]), vx=float(v[0]), vy=float(v[1]))
                        for tr, p, v in zip(values["tracks"], odom([tr.position for tr in values["tracks"]]),
                                            np.array([tr.velocity for tr in values["tracks"]]) @ rot.T,
                                            strict=True)),
        "group": values["group"],
        "space": replace(values["space"], centres=odom(values["space"].centres).reshape(values["space"].centres.shape),
                         yaw=dyaw),
        "cell": Cell(CHOSEN[0], CHOSEN[1], *odom([values["cell"].x, values["cell"].y])[0]),
        "goal": Goal(*odom([values["goal"].x, values["goal"].y])[0], t=T),
        "path": np.column_stack([odom(values["path"][:, :2]), values["path"][:, 2]]),
    }
    b = beliefs_from_tree(moved, rot, trans, T)
    assert np.allclose(b.tracks, world.tracks)
    assert np.allclose(b.group, world.group)
    assert np.allclose(b.space.centres, world.space.centres) and b.space.yaw == pytest.approx(0.0)
    assert np.allclose(b.space.chosen, (6.5, 0.0)) and np.allclose(b.goal, (6.5, 0.0))
    assert np.allclose(b.path, world.path)


def test_missing_stale_and_foreign_values_draw_nothing(td):
    assert beliefs_from_tree({}, *IDENTITY, T).layers() == frozenset()
    img = td.background()
    draw_beliefs(td, img, Beliefs())
    assert np.array_equal(img, td.background())
    # a tree with tracks only (a baseline): rings, and no grid, hull or path
    only = beliefs_from_tree({"tracks": tree_values()["tracks"]}, *IDENTITY, T)
    assert only.layers() == {"tracks"}
    img = td.background()
    draw_beliefs(td, img, only)
    assert count(img, render.TRACK_COLOUR, tol=60) > 50
    for colour in (render.FREE_CELL_COLOUR, render.UNSAFE_CELL_COLOUR, render.PATH_COLOUR, render.BELIEVED_COLOUR):
        assert count(img, colour) == 0
    # left over from a tick more than FRESH_S ago (the branch stopped running): not drawn
    values = tree_values()
    old = T - FRESH_S - 0.1
    stale = {**values, "space": replace(values["space"], t=old), "group": Group(members=frozenset({1, 2}), t=old),
             "goal": Goal(x=6.5, y=0.0, t=old)}
    assert beliefs_from_tree(stale, *IDENTITY, T).layers() == {"tracks", "path"}
    # a stopped controller's empty plan, and values of other types under the same keys
    foreign = {"tracks": "people", "group": {1, 2}, "space": None, "cell": (1, 1), "goal": 3.0,
               "path": np.zeros((0, 3))}
    assert beliefs_from_tree(foreign, *IDENTITY, T).layers() == frozenset()


def test_the_legend_names_only_the_layers_present():
    bare = legend_strip(1040, frozenset())
    assert count(bare, render.PATH_COLOUR) == 0 and count(bare, render.FREE_CELL_COLOUR) == 0
    full = legend_strip(1040, frozenset({"points", "tracks", "group", "space", "path"}))
    assert count(full, render.PATH_COLOUR) > 0 and count(full, render.FREE_CELL_COLOUR) > 0
    assert legend_strip(500, frozenset({"points", "tracks", "group", "space", "path"})).shape[0] > full.shape[0]


@pytest.mark.slow
def test_a_recorded_lidar_episode_shows_the_beliefs(tmp_path, monkeypatch):
    from bt_companion.sim.recorder import Recorder
    from bt_companion.sim.runner import run_episode

    kept: list[Recorder] = []
    write = Recorder.write
    monkeypatch.setattr(Recorder, "write", lambda self, result: (kept.append(self), write(self, result))[1])
    run_episode("s3_member_leaves", "companion", 0, perception="lidar", record_dir=tmp_path, duration_s=4.0)
    # the beliefs lie over the truth in the world frame: the plan starts at the robot, the
    # believed members' tracks stand on true people
    late = [f for f in kept[0].frames if f.t >= 1.5]
    assert late and all(f.beliefs is not None and f.beliefs.path is not None for f in late)
    for f in late:
        assert f.beliefs is not None and f.beliefs.path is not None and f.beliefs.group is not None
        assert math.dist(f.beliefs.path[0], f.robot[:2]) < 0.3
        truth = f.pos[f.present]
        assert len(f.beliefs.group) >= 2
        assert all(np.linalg.norm(truth - m, axis=1).min() < 0.5 for m in f.beliefs.group)
    video = cv2.VideoCapture(str(tmp_path / "video.mp4"))
    frames = []
    while True:
        ok, img = video.read()
        if not ok:
            break
        frames.append(img)
    video.release()
    assert len(frames) >= 40
    every = frozenset({"points", "tracks", "group", "space", "path", "goal"})
    header = 26 + legend_strip(frames[0].shape[1], every).shape[0]  # the status line and the legend

    def lit(img: np.ndarray, colour: tuple[int, int, int], tol: int) -> int:
        return count(img[header:], colour, tol)

    # after the first second the tree has a group, a grid and a plan (the codec blurs colours a little)
    late = frames[15:]
    assert all(lit(f, render.PATH_COLOUR, 60) > 30 for f in late)  # the MPPI path and the chosen cell
    assert all(lit(f, render.FREE_CELL_COLOUR, 12) > 500 for f in late)  # the grid's free tiles
    assert all(lit(f, render.UNSAFE_CELL_COLOUR, 12) > 100 for f in late)  # unsafe tiles round the members
    assert all(lit(f, render.BELIEVED_COLOUR, 50) > 50 for f in late)  # the group's hull
    assert lit(frames[-1], render.POINT_COLOUR, 40) > 10  # LiDAR returns
