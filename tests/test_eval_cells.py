"""``eval-cells``: the scene generator, the checker of the paper's three criteria, the command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bt_companion.cli import main
from bt_companion.model import Group, RobotState
from bt_companion.reasoning.base import CellAnswer
from bt_companion.reasoning.cells_eval import (
    DT,
    Criteria,
    _Memory,
    check,
    generate_scene,
    observe,
    run_scene,
    summarise,
)
from bt_companion.reasoning.geometric import GeometricReasoner
from bt_companion.space import build_space


def test_generator_covers_the_benchmark():
    scenes = [generate_scene(k) for k in range(30)]
    assert {s.n_people for s in scenes} == set(range(5, 13))
    assert {s.kind for s in scenes} == {"steady", "leave", "join"}
    assert all(len(s.obstacles) > 0 for s in scenes)
    for s in scenes:
        if s.kind == "leave":
            assert s.event_id in s.base_members and s.event_id not in s.members_at(s.times[-1])
        if s.kind == "join":
            assert s.event_id not in s.base_members and s.event_id in s.members_at(s.times[-1])
    a, b = generate_scene(4, seed=1), generate_scene(4, seed=1)
    assert np.array_equal(a.pos, b.pos)
    assert not np.array_equal(generate_scene(4, seed=2).pos[0], a.pos[0])


def _setup(index: int = 0, t: float = 5.0):
    gs = generate_scene(index)
    i = int(round(t / DT))
    members = gs.members_at(t)
    rng = np.random.default_rng(0)
    robot = RobotState(t=t, x=float(gs.pos[0, i, 0]), y=float(gs.pos[0, i, 1]) - 2.0, yaw=0.0)
    scene = observe(gs, t, robot, rng)
    group = Group(frozenset(members), t)
    return gs, scene, group, build_space(scene, group)


def _answer(space, row, col, t=5.0):
    return CellAnswer(space.cell(row, col), "", 0.0, "test", t)


def test_checker_passes_the_geometric_answer_and_flags_bad_ones():
    gs, scene, group, space = _setup()
    good = GeometricReasoner().select_cell(scene, group, space, None)
    v = check(gs, 5.0, space, good, _Memory(), Criteria())
    assert v.success, v.reasons
    # A cell on a member: outside the valid region (unsafe) and interfering.
    rows, cols = np.nonzero(space.unsafe & (space.member_distance < 0.3))
    bad = check(gs, 5.0, space, _answer(space, rows[0] + 1, cols[0] + 1), _Memory(), Criteria())
    assert not bad.valid and not bad.no_interference and not bad.success
    # The middle of the front column: ahead of the walking group's path.
    loc = space.to_local(space.centres)
    ahead = np.nonzero((loc[..., 0] > space.x_max + 0.6) & (np.abs(loc[..., 1]) < 0.3) & ~space.unsafe)
    v = check(gs, 5.0, space, _answer(space, ahead[0][0] + 1, ahead[1][0] + 1), _Memory(), Criteria())
    assert not v.smooth_social and any("front" in r for r in v.reasons)
    # No cell at all.
    none = CellAnswer(None, "", 0.0, "test", 5.0, error="not_json")
    assert not check(gs, 5.0, space, none, _Memory(), Criteria()).success


def test_checker_smoothness_jump_without_need():
    gs, scene, group, space = _setup()
    mem = _Memory()
    first = GeometricReasoner().select_cell(scene, group, space, None)
    assert check(gs, 5.0, space, first, mem, Criteria()).success
    # Same instant, a safe cell on the other side of the group: a swing nothing forced.
    loc = space.to_local(space.centres)
    v_first = space.to_local(np.array([first.cell.x, first.cell.y]))[1]
    other = np.nonzero((np.sign(loc[..., 1]) == -np.sign(v_first)) & (np.abs(loc[..., 1]) > 1.5)
                       & (np.abs(loc[..., 0]) < 0.5) & ~space.unsafe)
    swing = _answer(space, other[0][0] + 1, other[1][0] + 1)
    v = check(gs, 5.0, space, swing, mem, Criteria())
    assert not v.smooth_social and any("jumped" in r for r in v.reasons)


def test_criteria_thresholds_are_not_the_reasoners():
    cr = Criteria()
    cp = GeometricReasoner().cell_params
    assert cr.between_angle_deg != cp.between_angle_deg and cr.front_max_m != cp.front_margin_m


@pytest.mark.slow
def test_geometric_beats_baselines_on_the_benchmark():
    rng = np.random.default_rng(0)

    def random_safe(scene, group, space, previous):
        cells = space.safe_cells()
        c = cells[int(rng.integers(len(cells)))]
        return CellAnswer(c, "", 0.0, "random", scene.t)

    geo, rnd = [], []
    reasoner = GeometricReasoner()
    for k in range(30):
        gs = generate_scene(k)
        geo += run_scene(gs, reasoner.select_cell)
        rnd += run_scene(gs, random_safe)
    g, r = summarise("geometric", geo), summarise("random", rnd)
    assert g.answers == r.answers >= 30 * 15
    assert g.success_pct >= 95.0
    assert r.success_pct < 70.0
    assert g.latency_ms_median_12 is not None


@pytest.mark.slow
def test_command_json_and_errors(tmp_path, capsys):
    out_csv = tmp_path / "cells.csv"
    assert main(["eval-cells", "--json", "--csv", str(out_csv)]) == 0
    r = json.loads(capsys.readouterr().out)
    assert set(r) >= {"backend", "profile", "scenes", "answers", "success_pct", "criteria_pct",
                      "scene_success_pct", "latency_ms", "success_pct_by_kind", "failures"}
    assert r["backend"] == "geometric" and r["scenes"] == 30
    assert set(r["criteria_pct"]) == {"valid_region", "no_interference", "smooth_social"}
    assert out_csv.read_text().splitlines()[0].startswith("scene,kind,people,t,row,col,latency_ms")
    assert main(["eval-cells", "--scenes", "5"]) == 2
    assert "at least 30" in capsys.readouterr().err
    cfg = tmp_path / "run.yaml"
    cfg.write_text("reasoners:\n  offline: {backend: geometric, params: {switch_margin: 0.7}}\n")
    assert main(["eval-cells", "--config", str(cfg), "--reasoner", "nosuch"]) == 2
    assert "nosuch" in capsys.readouterr().err
    assert main(["eval-cells", "--config", str(cfg), "--reasoner", "offline"]) == 0


@pytest.mark.parametrize("bad", ["reasoners: [1, 2]\n", ": : :\n"])
def test_command_bad_config(tmp_path, capsys, bad):
    cfg = tmp_path / "run.yaml"
    cfg.write_text(bad)
    assert main(["eval-cells", "--config", str(cfg)]) == 2
    assert "Traceback" not in capsys.readouterr().err
