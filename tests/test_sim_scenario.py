"""Scenario files: every installed one loads; errors name file, line and field; unknown keys fail."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from bt_companion.cli import main
from bt_companion.errors import UserError
from bt_companion.sim.scenario import jitter, load_scenario, parse_scenario, scenario_names

GOOD = """\
format: bt_companion.scenario/1
name: tiny
duration_s: 10
world: {bounds_m: {x: [-5, 20], y: [-5, 5]}}
robot: {start: [0.0, -1.2, 0.0]}
people:
  - {id: 1, start: [1.0, 0.0], speed_mps: 1.1, path: [[10, 0]], group: companion}
  - {id: 2, start: [1.0, 0.8], speed_mps: 1.1, path: [[10, 0.8], {to: [12, 2], speed_mps: 0.8, wait_s: 2}]}
events:
  - {t_s: 5, person: 2, joins: companion}
obstacles:
  - {box: {center: [15, -2.0], size: [2, 1], yaw: 0.2}}
  - {cylinder: {center: [16, 2.5], radius: 0.3}}
randomize: {position_m: 0.1, speed_frac: 0.1, start_delay_s: 0.5}
"""


def _error(text: str) -> str:
    with pytest.raises(UserError) as info:
        parse_scenario(textwrap.dedent(text), "bad.yaml")
    return str(info.value)


def test_all_installed_scenarios_load():
    names = scenario_names()
    for required in ("s1_baseline", "s2_obstacles", "s3_member_leaves", "s4_member_joins", "s5_formation_change",
                     "group_size_3", "group_size_5", "group_size_7", "group_size_9", "group_size_12"):
        assert required in names
    for name in names:
        sc = load_scenario(name)
        assert sc.name == name
        assert any(p.group == "companion" for p in sc.people)


def test_good_scenario_parses_every_field():
    sc = parse_scenario(GOOD, "good.yaml")
    assert sc.bounds == (-5, 20, -5, 5)
    assert sc.people[1].path[1].speed_mps == 0.8 and sc.people[1].path[1].wait_s == 2
    assert sc.events[0].kind == "joins" and sc.events[0].person == 2
    assert sc.obstacles[0].yaw == pytest.approx(0.2)
    assert sc.randomize.start_delay_s == 0.5


def test_unknown_key_names_file_line_field_and_suggests():
    msg = _error(GOOD.replace("speed_mps: 1.1, path: [[10, 0]]", "speeed_mps: 1.1, path: [[10, 0]]"))
    assert msg.startswith("bad.yaml:7: people[0]:")
    assert "unknown key 'speeed_mps'" in msg and "did you mean 'speed_mps'" in msg


def test_wrong_type_names_the_nested_field():
    msg = _error(GOOD.replace("{to: [12, 2], speed_mps: 0.8", "{to: [12, 2], speed_mps: fast"))
    assert msg.startswith("bad.yaml:8: people[1].path[1].speed_mps:") and "expected a number" in msg


@pytest.mark.parametrize(("old", "new", "expect"), [
    ("format: bt_companion.scenario/1", "format: bt_companion.scenario/2", "format: expected"),
    ("person: 2, joins", "person: 7, joins", "events[0].person: no person with id 7"),
    ("{t_s: 5, person: 2, joins: companion}", "{t_s: 5, person: 2}", "exactly one of 'leaves"),
    ("start: [1.0, 0.0]", "start: [1.0, 9.0]", "people[0].start: point (1, 9) is not inside"),
    ("path: [[10, 0]]", "path: [[15, -2]]", "people[0].path[0]: point (15, -2) is inside"),
    ("duration_s: 10", "duration_s: -1", "duration_s: must be > 0"),
    ("  - {id: 2,", "  - {id: 1,", "duplicate person id 1"),
    ("radius: 0.3", "radius: 0.3, colour: red", "unknown key 'colour'"),
])
def test_semantic_errors(old, new, expect):
    assert old in GOOD
    assert expect in _error(GOOD.replace(old, new))


@pytest.mark.parametrize(("old", "new", "expect"), [
    # Nonsense that used to be accepted (issue 10): nobody to accompany, 1000 m/s, a robot on a person.
    ("path: [[10, 0]], group: companion}", "path: [[10, 0]]}",
     "bad.yaml:7: people: nobody is in the 'companion' group"),
    ("{to: [12, 2], speed_mps: 0.8,", "{to: [12, 2], speed_mps: 1000,",
     "bad.yaml:8: people[1].path[1].speed_mps: 1000 m/s is not a walking speed (max 3)"),
    ("speed_mps: 1.1, path: [[10, 0]]", "speed_mps: 3.5, path: [[10, 0]]",
     "bad.yaml:7: people[0].speed_mps: 3.5 m/s is not a walking speed"),
    ("robot: {start: [0.0, -1.2, 0.0]}", "robot: {start: [1.2, 0.1, 0.0]}",
     "bad.yaml:5: robot.start: (1.2, 0.1) is 0.22 m from the start of people[0] (id 1)"),
    ("duration_s: 10", "duration_s: 7200", "duration_s: 7200 s is longer than 3600 s"),
])
def test_implausible_scenarios_refused_saying_where(old, new, expect):
    assert old in GOOD
    msg = _error(GOOD.replace(old, new))
    assert msg.startswith("bad.yaml:") and expect in msg, msg


def test_missing_key_and_bad_yaml():
    assert "missing required key 'people'" in _error(GOOD.split("people:")[0])
    assert _error("a: [1, 2\n").startswith("bad.yaml:")


def test_jitter_is_per_seed_and_bounded():
    sc = parse_scenario(GOOD, "good.yaml")
    a = jitter(sc, np.random.default_rng(1))
    b = jitter(sc, np.random.default_rng(1))
    c = jitter(sc, np.random.default_rng(2))
    assert a == b and a != c
    for p0, p1 in zip(sc.people, c.people, strict=True):
        assert abs(p1.start[0] - p0.start[0]) <= 0.1 + 1e-9
        assert abs(p1.speed_mps / p0.speed_mps - 1) <= 0.1 + 1e-9
        assert 0 <= p1.start_delay_s <= 0.5


def test_cli_reports_unknown_scenario_in_one_line(capsys):
    assert main(["sim", "--scenario", "s3_member_leave", "--tree", "follow_nearest", "--seed", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "did you mean 's3_member_leaves'" in err
