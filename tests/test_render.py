"""The two VLM pictures and ``bt-companion render``."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from reasoning_helpers import SimpleGrid, group_scene, walking_track

from bt_companion.cli import main
from bt_companion.model import Group, RobotState, Scene
from bt_companion.reasoning import render
from bt_companion.space import build_space


def colour_pixels(img: np.ndarray, colour) -> np.ndarray:
    return np.argwhere(np.all(img == np.array(colour, dtype=np.uint8), axis=2))


def test_group_image_shows_every_person_robot_and_far_people():
    scene = group_scene()
    far = walking_track(20, 60.0, 0.0, 0.0, 0.0)
    scene = Scene(t=scene.t, robot=scene.robot, tracks=(*scene.tracks, far), obstacles=scene.obstacles)
    img = render.render_group_image(scene, robot_trail=np.array([[8.0, 7.6, -1.3], [10.0, 9.8, -1.3]]))
    assert img.dtype == np.uint8 and img.shape[1] == 768
    colours = render.person_colours(scene.track_ids)
    assert len(set(colours.values())) == len(colours)  # distinct colours, also for IDs 2 and 12
    for tr in scene.tracks:
        assert len(colour_pixels(img, colours[tr.id])) > 20, f"person {tr.id} is not drawn"
    # The robot (blue) sits at the centre of the map area, where the robot frame's origin is.
    robot_px = colour_pixels(img, render.ROBOT)
    centre = robot_px.mean(axis=0)
    assert abs(centre[1] - 384) < 12 and abs(centre[0] - (34 + 384)) < 12
    # The robot faces right: a person ahead (+x) of it is drawn right of the centre.
    ahead = colour_pixels(img, colours[9]).mean(axis=0)
    assert ahead[1] > centre[1] and ahead[0] < centre[0]  # ahead and to the left (up)


def test_group_image_rotates_with_the_robot():
    """The view is the robot's frame: turning robot and world together changes nothing."""
    base = group_scene()
    yaw = 0.9
    c, s = math.cos(yaw), math.sin(yaw)

    def turn(x, y):
        return c * x - s * y, s * x + c * y

    tracks = []
    for tr in base.tracks:
        h = tr.history.copy()
        h[:, 1], h[:, 2] = turn(tr.history[:, 1], tr.history[:, 2])
        x, y = turn(tr.x, tr.y)
        vx, vy = turn(tr.vx, tr.vy)
        tracks.append(type(tr)(id=tr.id, t=tr.t, x=x, y=y, vx=vx, vy=vy, history=h))
    rx, ry = turn(base.robot.x, base.robot.y)
    ox, oy = turn(base.obstacles[:, 0], base.obstacles[:, 1])
    turned = Scene(t=base.t, robot=RobotState(t=base.t, x=rx, y=ry, yaw=yaw), tracks=tuple(tracks),
                   obstacles=np.column_stack([ox, oy]))
    a = render.render_group_image(base)
    b = render.render_group_image(turned)
    colours = render.person_colours(base.track_ids)
    for tid in base.track_ids:
        pa = colour_pixels(a, colours[tid]).mean(axis=0)
        pb = colour_pixels(b, colours[tid]).mean(axis=0)
        assert np.linalg.norm(pa - pb) < 4.0


@pytest.mark.parametrize("yaw", [0.0, 0.6, -2.0])
def test_grid_frame_recovered_from_cells(yaw):
    grid = SimpleGrid(n_cols=9, n_rows=7, origin=(3.0, -1.0), yaw=yaw)
    frame = render.GridFrame.of(grid)
    for row, col in [(1, 1), (7, 9), (3, 5)]:
        assert frame.grid(grid.cell(row, col).position)[0] == pytest.approx([col, row])


def test_space_image_marks_unsafe_cells_and_labels_indices():
    scene = group_scene()
    group = Group(frozenset({1, 2, 3}), scene.t)
    space = build_space(scene, group)
    previous = next(c for c in space.safe_cells() if c.row == 1)
    img = render.render_space_image(scene, group, space, previous=previous)
    lay = render.SpaceLayout.of(space.n_cols, space.n_rows)
    assert img.shape[1] == lay.width and img.shape[0] == lay.height + render.FOOTER_PX  # + legend footer
    robot_d = np.linalg.norm(space.centres - scene.robot.position, axis=2)
    trail_pts = np.vstack([tr.history[:, 1:3] for tr in scene.tracks])
    trail_d = np.min(np.linalg.norm(space.centres[:, :, None, :] - trail_pts[None, None], axis=3), axis=2)
    # nothing drawn over the probe: no person, robot or trail near the cell
    clear_of_people = (space.person_distance > 0.45) & (robot_d > 0.75) & (trail_d > 0.4)
    checked = 0
    for row in range(1, space.n_rows + 1):
        for col in range(1, space.n_cols + 1):
            if not clear_of_people[row - 1, col - 1]:
                continue
            x0, y0, x1, y1 = lay.cell_box(row, col)
            probe = img[(y0 + y1) // 2, x0 + 3]  # mid left edge: off the red X and off the centre
            want = render.UNSAFE_FILL if not space.is_safe(row, col) else render.WHITE
            if (row, col) == (previous.row, previous.col):
                continue
            assert tuple(int(v) for v in probe) == tuple(want), (row, col)
            checked += 1
    assert checked > space.n_rows * space.n_cols // 2
    x0, y0, x1, y1 = lay.cell_box(previous.row, previous.col)
    assert tuple(int(v) for v in img[y0 + 3, (x0 + x1) // 2]) == render.PREVIOUS
    colours = render.person_colours(scene.track_ids)
    for tid in (1, 2, 3):
        assert len(colour_pixels(img, colours[tid])) > 50


def test_png_round_trip():
    img = render.render_group_image(group_scene(), size_px=256)
    back = cv2.imdecode(np.frombuffer(render.encode_png(img), np.uint8), cv2.IMREAD_COLOR)
    assert np.array_equal(back, img)


def test_render_command_writes_both_pictures(tmp_path, capsys):
    out = tmp_path / "pics"
    assert main(["render", "--scenario", "s3_member_leaves", "--t", "6", "-o", str(out)]) == 0
    for name in ("group_t6.png", "space_t6.png"):
        img = cv2.imread(str(out / name))
        assert img is not None and img.shape[0] > 300
    prompt = (out / "space_t6.txt").read_text()
    assert "select_cell@" in prompt and "columns by" in prompt
    assert "true companions 1, 2, 3" in capsys.readouterr().out


def test_render_command_bad_time(tmp_path, capsys):
    assert main(["render", "--scenario", "s3_member_leaves", "--t", "-1", "-o", str(tmp_path)]) == 2
    assert "--t must be within" in capsys.readouterr().err
    assert main(["render", "--scenario", "no_such_scenario", "--t", "1", "-o", str(tmp_path)]) == 2
