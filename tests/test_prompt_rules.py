"""The prompts state every rule their answers are checked against, with the live numbers, and
the pictures carry what the paper's carry (trajectories; the one-shot example as an image).

The validator is ``reasoning/parse.py`` (``parse_group``, ``parse_cell``, ``check_cell``) and,
against the live scene, ``reasoning/questions.py`` (and the evidence check it applies to group
answers). A model cannot follow a rule it was never told, and a prompt that asks for what the
validator forbids (the old "one or two cells from the nearest member", inside the 1 m
clearance) wastes every answer that obeys it. Set ``PROMPT_PICS_DIR`` to keep the rendered
pictures for a look.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from reasoning_helpers import walking_track

from bt_companion.model import Group, RobotState, Scene
from bt_companion.reasoning import render
from bt_companion.reasoning.evidence import EvidenceConfig, settle_group_answer
from bt_companion.reasoning.parse import MAX_ANSWER_CHARS, AnswerRejected, parse_cell, parse_group
from bt_companion.reasoning.prompt_examples import (
    EXAMPLE_LABEL,
    cell_example,
    cell_example_png,
    group_example,
    group_example_png,
)
from bt_companion.reasoning.prompts import cell_values, format_number, load_prompt
from bt_companion.reasoning.vlm import VlmReasoner, VlmRequest
from bt_companion.space import InteractionSpace, SpaceParams, build_space

T = 10.0


class Recorder:
    """A VLM client that keeps every request and answers with a fixed text."""

    name = "recorder"

    def __init__(self) -> None:
        self.requests: list[VlmRequest] = []
        self.reply = ""

    def complete(self, request: VlmRequest) -> str:
        self.requests.append(request)
        return self.reply


def companion_scene() -> Scene:
    """Members 1, 2, 3 walk +x; stranger 8 stands near them, stranger 9 comes the other way;
    a pillar stands ahead on the group's right; a wall runs further right."""
    tracks = (
        walking_track(1, 10.0, 0.0, 1.1, 0.0, T),
        walking_track(2, 10.2, 0.8, 1.1, 0.0, T),
        walking_track(3, 9.5, 0.4, 1.1, 0.0, T),
        walking_track(8, 8.6, 2.3, 0.0, 0.0, T),
        walking_track(9, 14.0, 4.0, -1.0, 0.0, T),
    )
    angles = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
    pillar = np.column_stack([11.2 + 0.25 * np.cos(angles), -1.4 + 0.25 * np.sin(angles)])
    wall = np.array([[x, -2.8] for x in np.arange(6.0, 16.0, 0.1)])
    robot = RobotState(t=T, x=9.8, y=-1.3, yaw=0.0, vx=1.1)
    return Scene(t=T, robot=robot, tracks=tracks, obstacles=np.vstack([pillar, wall]))


def ask_both(params: SpaceParams | None = None) -> tuple[Scene, Group, InteractionSpace, VlmRequest, VlmRequest]:
    """Ask a VlmReasoner both questions about ``companion_scene`` and return what it sent."""
    scene = companion_scene()
    group = Group(frozenset({1, 2, 3}), T)
    space = build_space(scene, group, params)
    client = Recorder()
    reasoner = VlmReasoner(client, image_px=512)
    for k in range(5):  # the robot's trail: scenes seen over the last seconds
        t = T - 2.0 + 0.5 * k
        r = scene.robot
        earlier = RobotState(t=t, x=r.x - 1.1 * (T - t), y=r.y, yaw=0.0, vx=1.1)
        reasoner._remember_robot(Scene(t=t, robot=earlier, tracks=scene.tracks))
    client.reply = json.dumps({"reasoning": "1, 2, 3 walk together", "members": [1, 2, 3]})
    assert reasoner.identify_group(scene, Group(frozenset({1, 2, 3}), T - 1.0)).ok
    safe = space.safe_cells()[0]
    client.reply = json.dumps({"reasoning": "a safe cell", "row": safe.row, "col": safe.col})
    assert reasoner.select_cell(scene, group, space, None).ok
    group_request, cell_request = client.requests
    return scene, group, space, group_request, cell_request


def flat(text: str) -> str:
    """``text`` with every run of whitespace one space: the YAML blocks break lines anywhere."""
    return " ".join(text.split())


def decode(png: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None
    return img


def _clearance_claims(text: str) -> list[tuple[float, float]]:
    """Every "closer than X m (Y cells)" in ``text``, as numbers."""
    return [(float(m), float(c)) for m, c in re.findall(r"closer than ([\d.]+) m \(([\d.]+) cells?\)", text)]


@pytest.fixture(scope="module")
def asked() -> tuple[Scene, Group, InteractionSpace, VlmRequest, VlmRequest]:
    result = ask_both()
    out = os.environ.get("PROMPT_PICS_DIR")
    if out:  # keep the pictures for a look: real and example, both questions
        path = Path(out)
        path.mkdir(parents=True, exist_ok=True)
        _, _, _, g, c = result
        for name, png in (("group_real", g.image_png), ("group_example", g.example_png),
                          ("space_real", c.image_png), ("space_example", c.example_png)):
            (path / f"{name}.png").write_bytes(png)
        (path / "group_prompt.txt").write_text(g.system + "\n\n" + g.user)
        (path / "space_prompt.txt").write_text(c.system + "\n\n" + c.user)
    return result


# -- the cell question ------------------------------------------------------------------------
def test_cell_prompt_states_every_rule_with_live_numbers(asked):
    _, _, space, _, request = asked
    text = flat(request.user)
    p = space.params
    n, m = space.n_cols, space.n_rows
    assert "$" not in text and "$" not in request.system
    # the grid and its bounds (out_of_grid)
    assert f"{n} columns by {m} rows of {format_number(p.delta_m)} m cells" in text
    assert f'"row": <1..{m}>, "col": <1..{n}>' in text
    assert f"row within 1..{m} and col within 1..{n}" in text
    # unsafe cells and the clearances they were computed with (unsafe_cell), in metres and cells
    claims = _clearance_claims(text)
    person = (p.person_clearance_m, p.person_clearance_m / p.delta_m)
    obstacle = (p.obstacle_clearance_m, p.obstacle_clearance_m / p.delta_m)
    assert person in claims and obstacle in claims, claims
    assert all(c in (person, obstacle) for c in claims), claims
    assert "to any person" in text and "behind an obstacle" in text
    assert "An unsafe cell is never accepted" in text and "the cell is not unsafe" in text
    # the nearest allowed cells: beyond the clearance, never "one or two cells"
    assert "one or two cells" not in text
    assert f"the first cell that is not crossed out, beyond the {format_number(p.person_clearance_m)} m" in text
    # the JSON: keys, types, once each, nothing around it, reasoning first, length
    assert '"reasoning"' in text and "no other keys" in text and "each once" in text  # missing/unknown/duplicate
    assert 'JSON integers (4, not "4" or 4.0)' in text  # bad_type
    assert "one JSON object only, reasoning first" in text and "nothing before or after" in text  # not_json
    assert f"shorter than {MAX_ANSWER_CHARS} characters" in text  # too_long
    # questions.py: used for this group only, re-checked on the live grid
    assert "the answer is for this group (1, 2, 3)" in text and "checked again on the live grid" in text
    assert request.schema["properties"]["row"]["maximum"] == m and request.schema["properties"]["col"]["maximum"] == n
    assert load_prompt("select_cell").version >= 2


def test_cell_prompt_numbers_follow_the_space_params():
    """Placeholders, not typed-in numbers: another cell size and clearance show in the text."""
    params = SpaceParams(delta_m=0.4, person_clearance_m=1.2, obstacle_clearance_m=0.8)
    _, _, space, _, request = ask_both(params)
    text = flat(request.user)
    assert f"{space.n_cols} columns by {space.n_rows} rows of 0.4 m cells" in text
    claims = _clearance_claims(text)
    assert (1.2, 3.0) in claims and (0.8, 2.0) in claims, claims
    rules = text.split("Example")[0] + text.split("Now the real picture")[1]
    assert "1 m (2 cells)" not in rules and "0.5 m cells" not in rules, "a default number leaked into the rules"


def test_cell_values_match_the_live_objects(asked):
    scene, group, space, _, _ = asked
    values = cell_values(scene, group, space, None, trail_s=4.0)
    assert values["N"] == str(space.n_cols) and values["M"] == str(space.n_rows)
    assert float(values["cell_m"]) == space.params.delta_m
    assert float(values["person_clearance_m"]) == space.params.person_clearance_m
    assert float(values["person_clearance_cells"]) == space.params.person_clearance_m / space.params.delta_m
    # and the clearance is the one that made the cells unsafe: a safe cell is at least that far from everyone
    safe = ~space.unsafe
    assert np.all(space.person_distance[safe] >= space.params.person_clearance_m)
    assert np.any(space.person_distance[space.unsafe] < space.params.person_clearance_m)


# -- the group question -----------------------------------------------------------------------
def test_group_prompt_states_every_rule_with_live_numbers(asked):
    scene, _, _, request, _ = asked
    text = flat(request.user)
    ev = EvidenceConfig()
    assert "$" not in text
    ids = "1, 2, 3, 8, 9"
    assert f"It shows {len(scene.tracks)} people with IDs: {ids}" in text
    assert f"every member is one of the IDs written in the picture: {ids}" in text  # unknown_id
    assert "non-empty list of distinct JSON integers" in text  # empty_group, duplicate_id, bad_type
    assert '(3, not "3" or 3.0)' in text
    assert "exactly the two keys" in text and "each once, no other keys" in text
    assert "one JSON object only, reasoning first" in text and "nothing before or after" in text
    assert f"shorter than {MAX_ANSWER_CHARS} characters" in text
    # the evidence check (questions.py GroupQuestion.accept), with its thresholds
    assert f"within {format_number(ev.together_m)} m of each other" in text
    assert f"differ by at most {format_number(ev.speed_diff_mps)} m/s" in text
    assert "is left out" in text and "is kept" in text
    assert "Previous group: 1, 2, 3." in text
    assert request.schema["properties"]["members"]["items"]["enum"] == [1, 2, 3, 8, 9]
    assert load_prompt("identify_group").version >= 2


# -- the examples -----------------------------------------------------------------------------
def test_example_answers_pass_the_validator_on_their_example_scenes():
    cell = cell_example()
    answer = load_prompt("select_cell").example_answer
    parsed = parse_cell(json.dumps(answer), cell.space)
    assert (parsed.cell.row, parsed.cell.col) == (answer["row"], answer["col"])
    # what the example's text says about its picture holds on the example space
    sp = cell.space
    assert (sp.n_cols, sp.n_rows) == (7, 9) and sp.params == SpaceParams()
    assert {tr.id: sp.index_of(tr.position) for tr in cell.scene.tracks} == {1: (4, 4), 2: (6, 4), 5: (9, 1)}
    assert not sp.is_safe(cell.previous.row, cell.previous.col)  # "crossed out now"
    assert (cell.previous.row, cell.previous.col) == (2, 4)
    assert sp.obstacle_distance[1, 3] == pytest.approx(0.5)
    assert all(not sp.is_safe(r, 4) for r in range(3, 8))  # "rows 3 to 7 of column 4 are crossed out"
    assert sp.person_distance[7, 3] == pytest.approx(1.1)  # "1.1 m from member 2"
    text = flat(load_prompt("select_cell").example_picture)
    assert f"{format_number(sp.params.delta_m)} m cells" in text
    assert f"closer than {format_number(sp.params.person_clearance_m)} m (2 cells)" in text
    assert f"{format_number(sp.params.obstacle_clearance_m)} m to an obstacle" in text

    group = group_example()
    g_answer = load_prompt("identify_group").example_answer
    parsed_g = parse_group(json.dumps(g_answer), group.scene.track_ids, group.scene.t)
    assert parsed_g.group.members == frozenset(g_answer["members"])
    assert load_prompt("identify_group").example_previous == "1, 2, 3"
    assert group.previous.members == frozenset({1, 2, 3})
    settled = settle_group_answer(group.scene, parsed_g.group.members, group.previous, EvidenceConfig())
    assert settled.members == parsed_g.group.members and not settled.disagrees  # the tracks agree
    s = group.scene
    assert np.linalg.norm(s.track(3).position - s.track(1).position) == pytest.approx(4.2, abs=0.3)  # "about 4 m"
    assert np.linalg.norm(s.track(7).position - s.robot.position) == pytest.approx(5.0, abs=0.1)


def test_a_wrong_example_answer_would_be_caught():
    """The check above has teeth: an unsafe or out-of-grid example answer fails validation."""
    space = cell_example().space
    for row, col, reason in ((7, 4, "unsafe_cell"), (10, 4, "out_of_grid")):
        with pytest.raises(AnswerRejected) as info:
            parse_cell(json.dumps({"reasoning": "r", "row": row, "col": col}), space)
        assert info.value.reason == reason


def test_example_pictures_are_sent_first_and_rendered_once(asked):
    _, _, _, group_request, cell_request = asked
    assert group_request.example_png is group_example_png(512, 4.0)  # cached: the same bytes object
    assert cell_request.example_png is cell_example_png(4.0)
    for request in (group_request, cell_request):
        images = request.images()
        assert [png for _, png in images] == [request.example_png, request.image_png]
        assert "FIRST image" in request.user and "SECOND image" in request.user
        assert decode(request.example_png).shape[0] > 300
    # the example pictures say EXAMPLE in their header (red text): the real ones do not
    for request in (group_request, cell_request):
        ex, real = decode(request.example_png), decode(request.image_png)
        red_ex = np.all(ex[:62] == np.array(render.UNSAFE_LINE, np.uint8), axis=2).sum()
        red_real = np.all(real[:62] == np.array(render.UNSAFE_LINE, np.uint8), axis=2).sum()
        assert red_ex > 50 and red_real == 0, (red_ex, red_real)
    assert EXAMPLE_LABEL == "EXAMPLE"


# -- trajectories in the interaction-space picture ----------------------------------------------
def _near_colour(img: np.ndarray, xy: np.ndarray, colour: tuple[int, int, int], tol: int = 12, r: int = 3) -> bool:
    x, y = int(round(xy[0])), int(round(xy[1]))
    patch = img[y - r: y + r + 1, x - r: x + r + 1].astype(int)
    return bool(np.any(np.all(np.abs(patch - np.array(colour)) <= tol, axis=2)))


def _space_px(space: InteractionSpace, xy: np.ndarray) -> np.ndarray:
    """Pixel of an odom point in the interaction-space picture (the renderer's layout)."""
    frame = render.GridFrame.of(space)
    lay = render.SpaceLayout.of(space.n_cols, space.n_rows)
    g = frame.grid(xy)[0]
    return np.array([lay.margin + (g[0] - 0.5) * lay.cell_px,
                     lay.header + lay.margin + (space.n_rows - g[1] + 0.5) * lay.cell_px])


def test_space_picture_draws_the_trajectories(asked):
    scene, group, space, _, request = asked
    img = decode(request.image_png)
    colours = render.person_colours(scene.track_ids)
    for tid in sorted(group.members):
        tr = scene.track(tid)
        k = int(np.argmin(np.abs(tr.history[:, 0] - (T - 1.0))))  # where it was 1 s ago: inside the grid
        t_k, x_k, y_k = tr.history[k]
        want = render._fade(colours[tid], 0.75 * (T - t_k) / 4.0)
        assert _near_colour(img, _space_px(space, np.array([x_k, y_k + 0.0])), want), f"no trail of {tid}"
    # the robot's trail, 1 s behind it
    robot_then = np.array([scene.robot.x - 1.1, scene.robot.y])
    assert _near_colour(img, _space_px(space, robot_then), render._fade(render.ROBOT, 0.35))
    # without trails, the same pixels are not trail-coloured: the colour comes from the trail
    bare = render.render_space_image(scene, group, space, trail_s=0.0)
    tr = scene.track(1)
    k = int(np.argmin(np.abs(tr.history[:, 0] - (T - 1.0))))
    want = render._fade(colours[1], 0.75 * (T - tr.history[k, 0]) / 4.0)
    assert not _near_colour(bare, _space_px(space, tr.history[k, 1:3]), want)
    assert "path over the last 4 s" in flat(request.user)
