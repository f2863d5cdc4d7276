"""The one-shot examples' scenes, so the example is shown as a picture and not only described.

The paper's prompts pair a chain of thought with a one-shot example; a model that is told in
words what the example picture shows, but is shown only the real picture, has to map the
example's words onto marks it never saw. Here each question's example is a small synthetic
scene built to match the example's text in ``prompts/*.yaml`` (IDs, rows, columns, distances)
and its answer, drawn with the same renderer as the real pictures and sent as the first image.

The scenes use the project's default :class:`~bt_companion.space.SpaceParams` (the paper's
0.5 m cells and 1 m clearance), which is what the example text describes;
``tests/test_prompt_rules.py`` checks that each example answer passes the same validation as a
real answer on its example scene. The PNGs are rendered once per picture size (cached):
they never change during a run.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from bt_companion.model import Cell, Group, RobotState, Scene, Track
from bt_companion.reasoning import render
from bt_companion.space import InteractionSpace, SpaceParams, build_space

EXAMPLE_T = 20.0
EXAMPLE_LABEL = "EXAMPLE"
_HISTORY_S = 4.0  # what the examples' tracks remember (the tracker's default history window)
_STEP_S = 0.2


def _path_track(track_id: int, waypoints: list[tuple[float, float, float]]) -> Track:
    """A track that walked through ``waypoints`` ((t, x, y), linear in between), now at the last.

    Its velocity is that of the last leg, as a tracker would estimate it.
    """
    w = np.asarray(waypoints, dtype=float)
    ts = np.arange(EXAMPLE_T - _HISTORY_S, EXAMPLE_T + 1e-9, _STEP_S)
    xs = np.interp(ts, w[:, 0], w[:, 1])
    ys = np.interp(ts, w[:, 0], w[:, 2])
    dt = w[-1, 0] - w[-2, 0] if len(w) >= 2 else 1.0
    vx, vy = ((w[-1, 1:] - w[-2, 1:]) / dt) if len(w) >= 2 else (0.0, 0.0)
    return Track(id=track_id, t=EXAMPLE_T, x=float(w[-1, 1]), y=float(w[-1, 2]), vx=float(vx), vy=float(vy),
                 history=np.column_stack([ts, xs, ys]))


def _walker(track_id: int, x: float, y: float, vx: float, vy: float) -> Track:
    """A track at (x, y) now that walked at constant (vx, vy) over the history window."""
    t0 = EXAMPLE_T - _HISTORY_S
    return _path_track(track_id, [(t0, x - vx * _HISTORY_S, y - vy * _HISTORY_S), (EXAMPLE_T, x, y)])


def _robot_trail(robot: RobotState) -> np.ndarray:
    """The robot's (t, x, y) over the history window, walking at its own velocity."""
    vx, vy = robot.world_velocity()
    ts = np.arange(EXAMPLE_T - _HISTORY_S, EXAMPLE_T + 1e-9, _STEP_S)
    return np.column_stack([ts, robot.x - vx * (EXAMPLE_T - ts), robot.y - vy * (EXAMPLE_T - ts)])


@dataclass(frozen=True)
class GroupExample:
    """The identify_group example: the scene, the previous group and the robot's trail."""

    scene: Scene
    previous: Group
    robot_trail: np.ndarray


@dataclass(frozen=True)
class CellExample:
    """The select_cell example: scene, group, its interaction space, the previous cell, robot trail."""

    scene: Scene
    group: Group
    space: InteractionSpace
    previous: Cell
    robot_trail: np.ndarray


@cache
def group_example() -> GroupExample:
    """The group example's scene: 1 and 2 walk beside the robot, 3 has turned away (~4 m from 1),
    7 comes the other way 5 m ahead, a wall below; the previous group was 1, 2, 3."""
    robot = RobotState(t=EXAMPLE_T, x=0.0, y=0.0, yaw=0.0, vx=1.1)
    t0 = EXAMPLE_T - _HISTORY_S
    tracks = (
        _walker(1, 0.3, 1.0, 1.1, 0.0),
        _walker(2, -0.3, 1.8, 1.1, 0.0),
        # 3 walked beside 1 and 2, turned up 2.5 s ago and walks away from the group.
        _path_track(3, [(t0, -4.4, 0.4), (EXAMPLE_T - 2.5, -2.75, 0.4), (EXAMPLE_T, -2.75, 3.9)]),
        _walker(7, 5.0, -0.5, -1.0, 0.0),
    )
    wall = np.array([[x, -2.5] for x in np.arange(-6.0, 6.01, 0.1)])
    scene = Scene(t=EXAMPLE_T, robot=robot, tracks=tracks, obstacles=wall)
    return GroupExample(scene=scene, previous=Group(frozenset({1, 2, 3}), EXAMPLE_T - 1.0),
                        robot_trail=_robot_trail(robot))


@cache
def cell_example() -> CellExample:
    """The cell example's scene: members 1 and 2 walk right side by side (rows 4 and 6, column 4
    of a 7 x 9 grid), stranger 5 stands in the top-left corner, an obstacle lies ahead on the
    group's right (rows 1-2, columns 5-7), and the robot's previous cell (row 2, column 4) has
    become unsafe beside it; the robot is a little behind that cell."""
    members = (_walker(1, 0.0, -0.4, 1.1, 0.0), _walker(2, 0.0, 0.4, 1.1, 0.0))
    stranger = _walker(5, -1.6, 2.1, 0.0, 0.0)
    box = np.array([[x, y] for x in np.arange(0.5, 1.61, 0.1) for y in np.arange(-2.1, -1.39, 0.1)])
    # The robot lags a little behind its previous cell, so the picture shows that cell crossed out.
    robot = RobotState(t=EXAMPLE_T, x=-0.8, y=-1.5, yaw=0.0, vx=1.1)
    scene = Scene(t=EXAMPLE_T, robot=robot, tracks=(*members, stranger), obstacles=box)
    group = Group(frozenset({1, 2}), EXAMPLE_T)
    space = build_space(scene, group, SpaceParams())
    previous = space.cell(2, 4)
    return CellExample(scene=scene, group=group, space=space, previous=previous, robot_trail=_robot_trail(robot))


@cache
def group_example_png(size_px: int, trail_s: float) -> bytes:
    """The group example's picture as PNG, drawn like the real one at ``size_px`` (cached)."""
    ex = group_example()
    img = render.render_group_image(ex.scene, robot_trail=ex.robot_trail, size_px=size_px, trail_s=trail_s,
                                    label=EXAMPLE_LABEL)
    return render.encode_png(img)


@cache
def cell_example_png(trail_s: float) -> bytes:
    """The cell example's picture as PNG, drawn like the real one (cached)."""
    ex = cell_example()
    img = render.render_space_image(ex.scene, ex.group, ex.space, previous=ex.previous,
                                    robot_trail=ex.robot_trail, trail_s=trail_s, label=EXAMPLE_LABEL)
    return render.encode_png(img)


__all__ = ["EXAMPLE_LABEL", "CellExample", "GroupExample", "cell_example", "cell_example_png", "group_example",
           "group_example_png"]
