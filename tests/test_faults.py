"""Fault injection (docs/ARCHITECTURE.md "Faults"): the file format, and what each kind changes."""

from __future__ import annotations

import json
import math
import threading
import time
from collections import Counter

import numpy as np
import pytest
from reasoning_helpers import SimpleGrid, group_scene

from bt_companion.cli import main
from bt_companion.clock import ManualClock
from bt_companion.errors import UserError
from bt_companion.model import Group, VelocityCommand
from bt_companion.reasoning.base import CellAnswer, GroupAnswer
from bt_companion.reasoning.geometric import GeometricReasoner
from bt_companion.reasoning.profiles import ReasonerProfile
from bt_companion.reasoning.service import ReasonerService
from bt_companion.reasoning.vlm import VlmReasoner
from bt_companion.reasoning.worker import QuestionChannel
from bt_companion.sim.faults import (
    KINDS,
    FaultyLatency,
    FaultyReasoner,
    InattentivePeople,
    LidarDropout,
    ReasonerError,
    ReasonerHang,
    ReasonerLatency,
    ReasonerWrong,
    load_faults,
    parse_faults,
)
from bt_companion.sim.lidar import LidarConfig
from bt_companion.sim.people import People
from bt_companion.sim.runner import run_episode
from bt_companion.sim.scenario import parse_scenario
from bt_companion.sim.simulation import SimConfig, Simulation

HEAD = "format: bt_companion.faults/1\nfaults:\n"


def plan(*lines: str):
    return parse_faults(HEAD + "".join(f"  - {line}\n" for line in lines), "f.yaml")


def scene(people: str = "", duration: float = 10.0, extra: str = ""):
    people = people or ("  - {id: 1, start: [1.0, 0.0], speed_mps: 1.0, path: [[30, 0.0]], group: companion}\n"
                        "  - {id: 2, start: [1.0, 0.8], speed_mps: 1.0, path: [[30, 0.8]], group: companion}\n"
                        "  - {id: 5, start: [12.0, 3.0], speed_mps: 0.8, path: [[12.0, 3.0]]}")
    return parse_scenario(f"""\
format: bt_companion.scenario/1
name: faults
duration_s: {duration}
world: {{bounds_m: {{x: [-5, 40], y: [-6, 6]}}}}
robot: {{start: [0.0, -1.2, 0.0]}}
people:
{people}
{extra}
""", "faults.yaml")


# -- the file ---------------------------------------------------------------------------------
def test_a_valid_file_with_defaults_and_options():
    p = plan("{kind: reasoner_error, t_s: [8, 20], rate: 0.5}", "{kind: lidar_dropout, t_s: [1, .inf]}",
             "{kind: inattentive_people, t_s: [0, 5], people: [1, 2]}", "{kind: odom_freeze, t_s: [2, 3]}")
    err, drop, inatt, freeze = p.faults
    assert isinstance(err, ReasonerError) and err.rate == 0.5 and err.mode == "transport" and err.t_s == (8.0, 20.0)
    assert isinstance(drop, LidarDropout) and drop.fraction == 1.0 and drop.t_s[1] == math.inf
    assert isinstance(inatt, InattentivePeople) and inatt.people == (1, 2)
    assert freeze.future_s == 0.0 and freeze.where == "f.yaml:6"
    assert drop.active(1.0) and not err.active(20.0) and err.active(19.99)


def test_every_kind_works_with_kind_and_t_s_alone():
    p = plan(*[f"{{kind: {k}, t_s: [0, 1]}}" for k in KINDS])
    assert [f.kind for f in p.faults] == list(KINDS)
    for kind in ("reasoner_latency", "reasoner_hang", "reasoner_error", "reasoner_garbage", "reasoner_wrong",
                 "lidar_dropout", "lidar_noise", "odom_freeze", "odom_jump", "track_nan", "person_teleport",
                 "person_sprint", "inattentive_people", "tick_overrun"):
        assert kind in KINDS


@pytest.mark.parametrize(("body", "message"), [
    ("  - {kind: lidar_dropuot, t_s: [0, 1]}\n", "f.yaml:3: faults[0].kind: unknown fault kind 'lidar_dropuot' "
                                                  "(did you mean 'lidar_dropout'?)"),
    ("  - {kind: lidar_dropout, t_s: [0, 1], fracton: 0.5}\n", "f.yaml:3: faults[0]: unknown option 'fracton' "
                                                               "for lidar_dropout (did you mean 'fraction'?)"),
    ("  - {kind: reasoner_error, t_s: [0, 1]}\n  - {kind: reasoner_error, t_s: [0, 1],\n     rate: fast}\n",
     "f.yaml:5: faults[1]: rate must be a number in 0..1, got a str"),
    ("  - {kind: reasoner_error, t_s: [0, 1], rate: 1.5}\n", "rate must be a number in 0..1, got 1.5"),
    ("  - {kind: reasoner_wrong, t_s: [0, 1], mode: strangr}\n", "did you mean 'stranger'?"),
    ("  - {kind: inattentive_people, t_s: [0, 1], people: [1, x]}\n", "people must be a list of integers"),
    ("  - {kind: odom_jump, t_s: [0, 1], revert: 1}\n", "revert must be true or false, got 1"),
    ("  - {kind: odom_freeze, t_s: [5, 2]}\n", "f.yaml:3: faults[0].t_s: end must be > start"),
    ("  - {kind: odom_freeze, t_s: 5}\n", "faults[0].t_s: expected [start, end] in seconds, got 5"),
    ("  - {kind: odom_freeze, t_s: [-1, 2]}\n", "start must be a finite number >= 0"),
    ("  - {kind: odom_freeze}\n", "f.yaml:3: faults[0]: missing required key 't_s'"),
    ("  - {t_s: [0, 1]}\n", "missing required key 'kind'"),
    ("  - odom_freeze\n", "faults[0]: expected a mapping"),
])
def test_each_error_is_one_line_naming_file_and_line(body, message):
    with pytest.raises(UserError) as info:
        parse_faults(HEAD + body, "f.yaml")
    assert message in str(info.value) and "\n" not in str(info.value)


def test_format_and_top_level_keys_are_checked(tmp_path):
    with pytest.raises(UserError, match=r"f.yaml:1: format: expected 'bt_companion.faults/1'"):
        parse_faults("format: bt_companion.faults/2\nfaults: []\n", "f.yaml")
    with pytest.raises(UserError, match=r"f.yaml:2: unknown key 'fault' \(did you mean 'faults'\?\)"):
        parse_faults("format: bt_companion.faults/1\nfault: []\n", "f.yaml")
    with pytest.raises(UserError, match="cannot read"):
        load_faults(tmp_path / "missing.yaml")


def test_faults_list_prints_every_kind_with_options(capsys):
    assert main(["faults", "--list"]) == 0
    out = capsys.readouterr().out
    for kind in KINDS:
        assert f"\n{kind}  " in out
    assert "future_s: float (default 0.0" in out and "rate: float (default 1.0" in out
    assert main(["faults", "--list", "--json"]) == 0
    kinds = json.loads(capsys.readouterr().out)
    assert {k["kind"] for k in kinds} == set(KINDS)


def test_faults_check_and_a_bad_file_is_exit_2(tmp_path, capsys):
    good = tmp_path / "good.yaml"
    good.write_text(HEAD + "  - {kind: track_nan, t_s: [1, 2]}\n")
    assert main(["faults", "--check", str(good)]) == 0
    bad = tmp_path / "bad.yaml"
    bad.write_text(HEAD + "  - {kind: track_nan, t_s: [1, 2], feild: x}\n")
    assert main(["faults", "--check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {bad}:3: faults[0]: unknown option 'feild'") and err.count("\n") == 1


# -- sensors and people: what the tree sees ---------------------------------------------------------
def sim_with(p, perception="oracle", sc=None, **kw):
    cfg = SimConfig(perception=perception, lidar=LidarConfig(points=3000), **kw)
    return Simulation(sc or scene(), 0, cfg, faults=p)


def test_lidar_dropout_empties_scans_in_its_window():
    with sim_with(plan("{kind: lidar_dropout, t_s: [1.0, 2.0]}"), "lidar") as s:
        s.advance_to(0.95)
        assert len(s.sensor_frame().points) > 500
        s.advance_to(1.5)
        frame = s.sensor_frame()
        assert len(frame.points) == 0 and frame.points_t == pytest.approx(1.5)
        s.advance_to(2.05)
        assert len(s.sensor_frame().points) > 500


def test_missing_scans_keep_the_old_stamp_and_the_data_goes_stale():
    with sim_with(plan("{kind: lidar_dropout, t_s: [1.0, 3.0], fraction: 0.0, missing: 1.0}"), "lidar") as s:
        s.advance_to(2.5)
        assert s.sensor_frame().points_t == pytest.approx(0.9)
        assert s.sensor_frame().stamp == pytest.approx(0.9)
    with sim_with(plan("{kind: lidar_dropout, t_s: [1.0, 3.0], fraction: 0.0, missing: 1.0}")) as s:
        s.advance_to(2.5)  # oracle: no new sample either, and the frame says how old its tracks are
        frame = s.sensor_frame()
        assert frame.stamp == pytest.approx(0.9) and all(tr.t == pytest.approx(0.9) for tr in frame.tracks)


def test_oracle_dropout_hides_tracks_and_noise_moves_them():
    with sim_with(plan("{kind: lidar_dropout, t_s: [1.0, 2.0]}")) as s:
        s.advance_to(1.5)
        assert s.sensor_frame().tracks == ()
        s.advance_to(2.5)
        assert len(s.sensor_frame().tracks) == 3
    errs = []
    for p in (None, plan("{kind: lidar_noise, t_s: [0, 5], std_m: 0.5}")):
        with sim_with(p) as s:
            e = []
            for k in range(20):
                s.advance_to(0.1 * (k + 1))
                truth = {pid: s.people.pos[i] for i, pid in enumerate(s.ids)}
                e += [float(np.hypot(tr.x - truth[tr.id][0], tr.y - truth[tr.id][1])) for tr in s.sensor_frame().tracks]
            errs.append(np.mean(e))
    assert errs[0] < 0.1 < 0.3 < errs[1]


@pytest.mark.parametrize("future_s", [0.0, 0.5])
def test_odom_freeze_freezes_the_pose_while_stamps_advance(future_s):
    with sim_with(plan(f"{{kind: odom_freeze, t_s: [1.0, 3.0], future_s: {future_s}}}"), sc=scene()) as s:
        frames = []
        for k in range(1, 25):  # keep the command fresh (the base's watchdog would stop it)
            s.robot.command(VelocityCommand(1.0, 0.0, 0.0), s.t)
            s.advance_to(0.1 * k)
            if k in (12, 18, 24):
                frames.append(s.sensor_frame())
        first = frames[0].robot
        assert all(f.robot.x == first.x and f.robot.vx == first.vx for f in frames)
        assert [f.robot.t for f in frames] == pytest.approx([t + future_s for t in (1.2, 1.8, 2.4)])
        assert s.robot.x > first.x + 0.5  # the base itself moved on


def test_odom_freeze_makes_the_data_stale_for_the_metrics():
    p = plan("{kind: odom_freeze, t_s: [1.0, 3.0]}")
    with sim_with(p) as s:
        s.advance_to(4.0)
        r = s.metrics.result([])
        assert r["stale_s"] == pytest.approx(1.5, abs=0.06) and r["stale_stop_s"] == pytest.approx(0.0, abs=0.06)


def test_odom_jump_moves_odometry_and_the_tracks_with_it():
    with sim_with(plan("{kind: odom_jump, t_s: [1.0, 2.0], dx_m: 2.0, revert: true}")) as s:
        s.advance_to(0.95)
        before = s.sensor_frame()
        s.advance_to(1.05)
        during = s.sensor_frame()
        assert during.robot.x - before.robot.x == pytest.approx(2.0, abs=0.05)
        tb = {tr.id: tr for tr in before.tracks}
        assert all(tr.x - tb[tr.id].x > 1.8 for tr in during.tracks)  # odom moved: so did every track in it
        s.advance_to(2.05)
        assert s.sensor_frame().robot.x - before.robot.x == pytest.approx(0.0, abs=0.05)


def test_track_nan_puts_a_nan_in_the_nearest_members_track_only():
    with sim_with(plan("{kind: track_nan, t_s: [1.0, 2.0]}")) as s:
        s.advance_to(1.5)
        tracks = {tr.id: tr for tr in s.sensor_frame().tracks}
        assert math.isnan(tracks[1].x) and not math.isnan(tracks[1].y)  # member 1 is nearest the robot
        assert all(math.isfinite(tr.x) for i, tr in tracks.items() if i != 1)
        s.advance_to(2.5)
        assert all(math.isfinite(tr.x) for tr in s.sensor_frame().tracks)


def test_person_teleport_and_sprint_change_the_ground_truth():
    with sim_with(plan("{kind: person_teleport, t_s: [1.0, 2.0], person: 2, dy_m: 2.0}")) as s:
        s.advance_to(0.95)
        y0 = s.people.pos[s.people.index[2], 1]
        s.advance_to(1.05)
        assert s.people.pos[s.people.index[2], 1] - y0 == pytest.approx(2.0, abs=0.1)
    with sim_with(plan("{kind: person_sprint, t_s: [2.0, 6.0], speed_mps: 2.5}")) as s:
        s.advance_to(2.0)
        x0 = s.people.pos[s.people.index[1], 0]
        s.advance_to(5.0)
        assert (s.people.pos[s.people.index[1], 0] - x0) / 3.0 > 2.0  # member 1 (the first) sprints
        assert s.people.pos[s.people.index[1], 0] > s.people.pos[s.people.index[2], 0] + 2.0


def test_inattentive_people_walk_through_the_robots_position():
    walker = scene("  - {id: 1, start: [-3.0, -1.2], speed_mps: 1.0, path: [[8.0, -1.2]], group: companion}")
    mins = {}
    for attentive in (True, False):
        with Simulation(walker, 0, SimConfig()) as s:
            people: People = s.people
            robot = np.array([s.robot.x, s.robot.y])
            d = []
            for k in range(160):
                people.attentive[:] = attentive
                people.step(k * 0.05, 0.05, robot)
                d.append(float(np.linalg.norm(people.pos[0] - robot)))
            mins[attentive] = min(d)
    assert mins[True] > 0.6 and mins[False] < 0.1


@pytest.mark.slow
def test_inattentive_people_collide_with_a_standing_robot():
    walker = scene("  - {id: 1, start: [-3.0, -1.2], speed_mps: 1.0, path: [[8.0, -1.2]], group: companion}",
                   duration=8.0)
    p = plan("{kind: inattentive_people, t_s: [0, .inf]}")
    from sim_test_skills import sim_registry

    from bt_companion.sim.runner import run_episode as run

    tree_text = "format: bt_companion/1\nmain: T\ntrees:\n  T:\n    root: {type: Stop}\n"
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "stop.yaml"
        path.write_text(tree_text)
        calm = run(walker, path, 0, registry=sim_registry())
        hit = run(walker, path, 0, registry=sim_registry(), faults=p)
    assert calm["collisions_at_rest"] == 0 and calm["min_person_distance_m"] > 0.6
    assert hit["collisions_at_rest"] >= 1 and hit["collisions_moving"] == 0 and "collided" in hit["failure_labels"]
    assert hit["fault_injections"] == {"inattentive_people": 1}


def test_tick_overrun_delays_the_command_in_sim_time():
    with sim_with(plan("{kind: tick_overrun, t_s: [1.0, 2.0], extra_s: 0.25}")) as s:
        io = s.faults.wrap_io(type("IO", (), {"command": lambda self, c: s.robot.command(c, s.t),
                                             "read": lambda self: s.sensor_frame()})())
        s.advance_to(0.5)
        io.command(VelocityCommand(0.5, 0, 0))
        s.faults.end_tick()
        assert s.t == pytest.approx(0.5)
        s.advance_to(1.0)
        io.command(VelocityCommand(0.5, 0, 0))
        assert s.t == pytest.approx(1.25) and s.robot.cmd_t == pytest.approx(1.25)
        io.command(VelocityCommand(0.5, 0, 0))  # one overrun a tick
        assert s.t == pytest.approx(1.25)
        s.faults.end_tick()
        s.faults.end_tick()  # a tick without a command overruns too
        assert s.t == pytest.approx(1.5)


def test_a_fault_naming_an_unknown_person_is_an_error():
    with pytest.raises(UserError, match=r"f.yaml:3: person_sprint: person 42 is not in scenario 'faults'"):
        sim_with(plan("{kind: person_sprint, t_s: [0, 1], person: 42}"))


# -- reasoners ------------------------------------------------------------------------------------
class FixedReasoner:
    """Names members 1, 2, 3 and cell (2, 3)."""

    name = "fixed"

    def __init__(self) -> None:
        self.calls = 0

    def identify_group(self, scene, previous):
        self.calls += 1
        return GroupAnswer(Group(frozenset({1, 2, 3}), scene.t), "", 0.001, self.name, scene.t)

    def select_cell(self, scene, group, space, previous):
        self.calls += 1
        return CellAnswer(space.cell(2, 3), "", 0.001, self.name, scene.t)


def faulty(inner, *faults, t=10.0, threaded=False):
    clock = {"t": t}
    return FaultyReasoner(inner, list(faults), profile="vlm", now=lambda: clock["t"], rng=np.random.default_rng(0),
                          counter=Counter(), release=threading.Event(), threaded=threaded, deadline_s=1.0), clock


def test_wrong_answers_are_well_formed_and_go_through_parsing():
    sc = group_scene()
    grid = SimpleGrid(unsafe={(1, 1), (2, 2)})
    r, _ = faulty(FixedReasoner(), ReasonerWrong(t_s=(0, 20), mode="stranger"))
    a = r.identify_group(sc, None)
    assert a.ok and a.group.members in ({1, 2, 3, 9}, {1, 2, 3, 12})
    r, _ = faulty(FixedReasoner(), ReasonerWrong(t_s=(0, 20), mode="drop_member"))
    assert len(r.identify_group(sc, None).group.members) == 2
    r, _ = faulty(FixedReasoner(), ReasonerWrong(t_s=(0, 20), mode="unsafe_cell"))
    a = r.select_cell(sc, Group(frozenset({1, 2, 3}), 10.0), grid, None)
    assert not a.ok and a.error.startswith("unsafe_cell") and r.rejections.counts == {"unsafe_cell": 1}
    r, _ = faulty(FixedReasoner(), ReasonerWrong(t_s=(0, 20), mode="out_of_grid"))
    assert r.select_cell(sc, Group(frozenset({1, 2, 3}), 10.0), grid, None).error.startswith("out_of_grid")
    r, _ = faulty(FixedReasoner(), ReasonerWrong(t_s=(0, 20), mode="far_cell"))
    a = r.select_cell(sc, Group(frozenset({1, 2, 3}), 10.0), grid, None)
    assert a.ok and (a.cell.row, a.cell.col) == (8, 9)  # safe, in the grid, and far from (2, 3)


def test_garbage_and_errors_are_rejected_and_counted_outside_their_window():
    sc = group_scene()
    inner = FixedReasoner()
    r, clock = faulty(inner, *plan("{kind: reasoner_garbage, t_s: [5, 15]}").faults)
    a = r.identify_group(sc, None)
    assert not a.ok and sum(r.rejections.counts.values()) == 1
    clock["t"] = 15.0
    assert r.identify_group(sc, None).ok
    r, _ = faulty(FixedReasoner(), ReasonerError(t_s=(0, 20)))
    a = r.identify_group(sc, None)
    assert not a.ok and a.error.startswith("transport") and r.rejections.counts == {"transport": 1}
    r, _ = faulty(FixedReasoner(), ReasonerError(t_s=(0, 20), rate=0.5))
    oks = sum(r.identify_group(sc, None).ok for _ in range(200))
    assert 70 < oks < 130
    r, _ = faulty(FixedReasoner(), ReasonerError(t_s=(0, 20), mode="exception"))
    with pytest.raises(RuntimeError, match="injected"):
        r.identify_group(sc, None)


class JsonClient:
    """A VLM client that answers members 1, 2, 3 / cell (2, 3) as JSON."""

    name = "json"

    def complete(self, request) -> str:
        if request.schema_name == "companion_group":
            return json.dumps({"reasoning": "beside the robot", "members": [1, 2, 3]})
        return json.dumps({"reasoning": "beside", "row": 2, "col": 3})


def test_a_vlm_reasoner_parses_the_injected_text_itself():
    sc = group_scene()
    vlm = VlmReasoner(JsonClient(), image_px=128)
    r, clock = faulty(vlm, *plan("{kind: reasoner_garbage, t_s: [5, 15], style: instruction}",
                                 "{kind: reasoner_wrong, t_s: [15, 20], mode: drop_member}",
                                 "{kind: reasoner_error, t_s: [20, 25]}").faults)
    assert r.rejections is vlm.rejections
    a = r.identify_group(sc, None)
    assert not a.ok and a.error.split(":")[0] in ("not_json", "unknown_field", "bad_type", "empty_group")
    clock["t"] = 16.0
    a = r.identify_group(sc, None)
    assert a.ok and len(a.group.members) == 2
    clock["t"] = 21.0
    assert r.identify_group(sc, None).error.startswith("transport")
    clock["t"] = 30.0
    assert r.identify_group(sc, None).group.members == {1, 2, 3}
    assert vlm.rejections.counts.get("transport") == 1


def test_latency_and_modelled_hang_delay_answers_in_sim_time():
    clock = {"t": 10.0}
    lat = FaultyLatency(None, [ReasonerLatency(t_s=(5, 15), extra_s=3.0), ReasonerHang(t_s=(20, 30))],
                        lambda: clock["t"], deadline_s=2.0, model_hang=True, counter=Counter())
    rng = np.random.default_rng(0)
    assert lat.sample(rng) == 3.0
    clock["t"] = 16.0
    assert lat.sample(rng) == 0.0
    clock["t"] = 21.0
    assert lat.sample(rng) >= 9.0  # past the deadline and the window: the worker abandons it


def test_the_service_filters_the_profiles_reasoner_never_the_fallback():
    class Filter:
        def __init__(self):
            self.seen = []

        def reasoner(self, profile, reasoner):
            self.seen.append(profile.name)
            return faulty(reasoner, ReasonerError(t_s=(0, 100)))[0]

        def latency(self, profile, question, latency):
            return FaultyLatency(latency, [ReasonerLatency(t_s=(0, 100), extra_s=1.0)], lambda: 0.0, 6.0, False,
                                 Counter())

    f = Filter()
    service = ReasonerService(ReasonerProfile(name="vlm", backend="geometric"), ManualClock(0.0), reasoner_filter=f)
    assert f.seen == ["vlm"] and isinstance(service.reasoner, FaultyReasoner)
    # the fallback is unfiltered, and an instance of its own: sharing the filtered one would let it
    # remember answers (its last cell) that a replay of the run, with the answers replaced, never sees
    assert isinstance(service.fallback, GeometricReasoner) and service.fallback is not service.reasoner.inner
    assert service.fallback_is_distinct
    assert all(isinstance(ch._latency, FaultyLatency) for ch in service.channels.values())
    plain = ReasonerService(ReasonerProfile(name="vlm", backend="geometric"), ManualClock(0.0))
    assert plain.fallback is plain.reasoner and not plain.fallback_is_distinct


def test_a_hung_threaded_call_is_retried_after_its_deadline():
    sc = group_scene()
    clock = ManualClock(0.0)
    release = threading.Event()
    r = FaultyReasoner(FixedReasoner(), [ReasonerHang(t_s=(0, 1000))], profile="vlm", now=clock.now,
                       rng=np.random.default_rng(0), counter=Counter(), release=release, threaded=True,
                       deadline_s=1.0)
    ch = QuestionChannel(r.identify_group, clock, name="vlm/group", deadline_s=1.0, max_age_s=5.0)
    try:
        ch.submit(sc, None)
        for _ in range(1, 40):
            clock.advance(0.1)
            time.sleep(0.002)
            ch.poll()
            if not ch.busy:
                ch.submit(sc, None)
        assert ch.stats.deadline_missed >= 1 and ch.stats.started >= 2
    finally:
        release.set()
        ch.close()


# -- end to end -----------------------------------------------------------------------------------
def test_a_scenario_without_companions_is_an_error():
    import dataclasses

    sc = scene()
    lonely = dataclasses.replace(sc, people=tuple(dataclasses.replace(p, group=None) for p in sc.people))
    with pytest.raises(UserError, match="no companion member"):
        run_episode(lonely, "companion", 0)


@pytest.mark.slow
def test_sim_json_with_faults_end_to_end(tmp_path, capsys, write_yaml):
    sc = write_yaml("short.yaml", """\
        format: bt_companion.scenario/1
        name: short
        duration_s: 6
        world: {bounds_m: {x: [-5, 40], y: [-6, 6]}}
        robot: {start: [0.0, -1.2, 0.0]}
        people:
          - {id: 1, start: [1.0, 0.0], speed_mps: 1.0, path: [[30, 0.0]], group: companion}
          - {id: 2, start: [1.0, 0.8], speed_mps: 1.0, path: [[30, 0.8]], group: companion}
        """)
    faults = write_yaml("f.yaml", HEAD + "  - {kind: lidar_dropout, t_s: [2, 4], fraction: 0.0, missing: 1.0}\n"
                                         "  - {kind: reasoner_error, t_s: [0, 6]}\n")
    assert main(["sim", "--scenario", str(sc), "--tree", "companion", "--json", "--faults", str(faults)]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["faults_file"] == str(faults) and r["fault_injections"]["lidar_dropout"] == 20
    assert r["fault_injections"]["reasoner_error"] >= 5
    assert r["stale_s"] == pytest.approx(1.6, abs=0.06)  # last sample at 1.9 s: stale from 2.4 s to 4 s
    assert r["stale_stop_s"] is not None and r["stale_stop_s"] < 1.0  # FreshData stops the robot
    for key in ("min_person_distance_m", "stranger_intrusion_s", "collisions_moving", "collisions_at_rest",
                "gate_interventions", "failure_labels", "command_limit_violations"):
        assert key in r
    bad = write_yaml("bad.yaml", HEAD + "  - {kind: nope, t_s: [0, 1]}\n")
    assert main(["sim", "--scenario", str(sc), "--tree", "companion", "--faults", str(bad)]) == 2
    assert f"{bad}:3: faults[0].kind: unknown fault kind 'nope'" in capsys.readouterr().err


@pytest.mark.slow
def test_a_nan_in_one_track_does_not_abort_the_run():
    r = run_episode(scene(duration=4.0), "companion", 0, faults=plan("{kind: track_nan, t_s: [1, 2]}"))
    assert r["duration_s"] == pytest.approx(4.0)
    assert not r["collision"] and r["min_person_distance_m"] > 0.45


def test_a_broken_track_is_held_on_its_last_estimate_and_let_go_after_the_hold():
    from bt_companion.model import Track
    from bt_companion.track_hold import FiniteTrackHold

    hold = FiniteTrackHold(hold_s=1.0)
    walker, other = Track(id=1, t=0.0, x=1.0, y=0.0, vx=1.0), Track(id=2, t=0.0, x=5.0, y=0.0)
    assert hold([walker, other], 0.0) == (walker, other)
    nan = Track(id=1, t=0.5, x=float("nan"), y=0.0)
    held = hold([nan, Track(id=3, t=0.5, x=0.0, y=0.0, vx=float("inf"))], 0.5)
    assert [tr.id for tr in held] == [1] and hold.held == 1  # never seen finite (id 3): dropped
    assert held[0].x == pytest.approx(1.5) and held[0].vx == 1.0 and 0 < held[0].confidence < 1
    assert hold([nan], 0.9)[0].x == pytest.approx(1.9)  # predicted from the last finite estimate
    assert hold([nan], 1.2) == ()  # longer than hold_s: let go
    assert hold([nan], 1.3) == ()
    hold([walker], 2.0)
    assert hold([], 2.1) == () and hold([nan], 2.2) == ()  # an ID that stopped being reported is forgotten
