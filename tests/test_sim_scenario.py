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


# --------------------------------------------------------------------------- body sizes and LiDAR dropout

SIZED = GOOD.replace("path: [[10, 0]], group: companion}", "path: [[10, 0]], group: companion, height_m: 1.2}")


def test_body_keys_parse_and_default():
    sc = parse_scenario(SIZED.replace("height_m: 1.2}", "height_m: 1.2, radius_m: 0.18}").replace(
        "start_delay_s: 0.5}", "start_delay_s: 0.5, body_height_m: [1.1, 2.0], lidar_dropout: 0.15}"), "s.yaml")
    assert (sc.people[0].height_m, sc.people[0].radius_m) == (1.2, 0.18)
    assert (sc.people[1].height_m, sc.people[1].radius_m) == (None, None)
    assert sc.randomize.body_height_m == (1.1, 2.0) and sc.randomize.lidar_dropout == 0.15
    plain = parse_scenario(GOOD, "good.yaml")
    assert plain.randomize.body_height_m is None and plain.randomize.lidar_dropout == 0.0
    # resolved by jitter: the defaults, and a radius in proportion to a given height
    j = jitter(parse_scenario(SIZED, "s.yaml"), np.random.default_rng(0))
    assert (j.people[1].height_m, j.people[1].radius_m) == (1.73, 0.225)
    assert j.people[0].height_m == 1.2 and j.people[0].radius_m == pytest.approx(0.225 * 1.2 / 1.73)


@pytest.mark.parametrize(("old", "new", "expect"), [
    ("height_m: 1.2}", "height_m: tall}", "bad.yaml:7: people[0].height_m: expected a number, got 'tall'"),
    ("height_m: 1.2}", "height_m: 2.6}", "bad.yaml:7: people[0].height_m: 2.6 m is not a body height (allowed: 0.8"),
    ("height_m: 1.2}", "height_m: 0.5}", "bad.yaml:7: people[0].height_m: 0.5 m is not a body height"),
    ("height_m: 1.2}", "height_m: 1.2, radius_m: [0.2]}", "bad.yaml:7: people[0].radius_m: expected a single value"),
    ("height_m: 1.2}", "height_m: 1.2, radius_m: 0.5}",
     "bad.yaml:7: people[0].radius_m: 0.5 m is not a shoulder half-width (allowed: 0.08 to 0.4 m)"),
    ("height_m: 1.2}", "height_m: 1.2, radius_m: 0.0}", "people[0].radius_m: 0 m is not a shoulder half-width"),
    ("height_m: 1.2}", "heigth_m: 1.2}", "bad.yaml:7: people[0]: unknown key 'heigth_m' (did you mean 'height_m'?)"),
    ("start_delay_s: 0.5}", "start_delay_s: 0.5, body_height_m: 1.5}",
     "bad.yaml:14: randomize.body_height_m: expected a list, got 1.5"),
    ("start_delay_s: 0.5}", "start_delay_s: 0.5, body_height_m: [1.1, 1.5, 2.0]}",
     "bad.yaml:14: randomize.body_height_m: expected [lo, hi] (2 numbers), got 3 items"),
    ("start_delay_s: 0.5}", "start_delay_s: 0.5, body_height_m: [1.1, x]}",
     "bad.yaml:14: randomize.body_height_m[1]: expected a number, got 'x'"),
    ("start_delay_s: 0.5}", "start_delay_s: 0.5, body_height_m: [0.5, 2.0]}",
     "bad.yaml:14: randomize.body_height_m[0]: 0.5 m is not a body height"),
    ("start_delay_s: 0.5}", "start_delay_s: 0.5, body_height_m: [1.8, 1.2]}",
     "bad.yaml:14: randomize.body_height_m: [1.8, 1.2]: lo must be < hi"),
    ("start_delay_s: 0.5}", "start_delay_s: 0.5, body_height_m: [1.5, 1.5]}", "lo must be < hi"),
    ("start_delay_s: 0.5}", "start_delay_s: 0.5, lidar_dropout: 1.0}",
     "bad.yaml:14: randomize.lidar_dropout: must be in [0, 1), got 1"),
    ("start_delay_s: 0.5}", "start_delay_s: 0.5, lidar_dropout: -0.1}", "randomize.lidar_dropout: must be in [0, 1)"),
    ("start_delay_s: 0.5}", "start_delay_s: 0.5, lidar_dropout: lots}",
     "bad.yaml:14: randomize.lidar_dropout: expected a number, got 'lots'"),
    ("start_delay_s: 0.5}", "start_delay_s: 0.5, body_width_m: [0.1, 0.2]}", "randomize: unknown key 'body_width_m'"),
])
def test_body_key_errors_name_file_line_field_and_value(old, new, expect):
    assert old in SIZED
    msg = _error(SIZED.replace(old, new))
    assert msg.startswith("bad.yaml:") and expect in msg and "\n" not in msg, msg


def test_body_heights_are_drawn_per_seed_in_range_and_leave_other_draws_alone():
    drawn = SIZED.replace("start_delay_s: 0.5}", "start_delay_s: 0.5, body_height_m: [1.0, 2.1]}")
    sc, plain = parse_scenario(drawn, "d.yaml"), parse_scenario(SIZED, "s.yaml")
    heights = []
    for seed in range(40):
        a = jitter(sc, np.random.default_rng(seed), body_rng=np.random.default_rng(1000 + seed))
        again = jitter(sc, np.random.default_rng(seed), body_rng=np.random.default_rng(1000 + seed))
        before = jitter(plain, np.random.default_rng(seed))
        assert a == again  # deterministic per seed
        # every other draw (starts, paths, speeds, delays) is what it is without body_height_m
        for p, q in zip(a.people, before.people, strict=True):
            assert (p.start, p.path, p.speed_mps, p.start_delay_s) == (q.start, q.path, q.speed_mps, q.start_delay_s)
        assert a.people[0].height_m == 1.2  # a person's own height wins
        assert 1.0 <= a.people[1].height_m <= 2.1
        assert a.people[1].radius_m == pytest.approx(0.225 * a.people[1].height_m / 1.73)
        heights.append(a.people[1].height_m)
    assert np.std(heights) > 0.2 and len(set(heights)) == 40
    # the default body stream is a child of the main one: drawing heights does not move it
    rng1, rng2 = np.random.default_rng(7), np.random.default_rng(7)
    jitter(sc, rng1)
    jitter(plain, rng2)
    assert rng1.random() == rng2.random()


def test_a_scenario_without_body_keys_plays_exactly_as_before():
    """No new key, no new draw: the episode's people and scans are those of the standard bodies."""
    from bt_companion.sim.simulation import SimConfig, Simulation

    sc = parse_scenario(GOOD, "good.yaml")
    with Simulation(sc, seed=3, config=SimConfig(perception="lidar")) as sim:
        assert sim.people.height_m.tolist() == [1.73, 1.73] and sim.people.radius_m.tolist() == [0.225, 0.225]
        base = jitter(sc, np.random.default_rng(np.random.SeedSequence(3).spawn(4)[0]))
        assert [(p.start, p.path, p.speed_mps) for p in sim.scenario.people] == \
            [(p.start, p.path, p.speed_mps) for p in base.people]
