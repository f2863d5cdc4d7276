"""Trees ticked in the simulator: motion and Stop, collisions, lag, group beliefs, seeds, the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import pytest
from sim_test_skills import sim_registry

from bt_companion.cli import main
from bt_companion.sim.lidar import LidarConfig
from bt_companion.sim.runner import run_episode
from bt_companion.sim.scenario import parse_scenario

CONTRACT_KEYS = {
    "success", "collision", "comfortable_distance_m", "min_member_distance_m", "intimate_intrusion_s", "lag_max_s",
    "group_id_accuracy", "membership_change_delay_s", "reasoner_calls", "reasoner_latency_s", "fallback_s",
    "tick_ms_p50", "tick_ms_p95", "real_time_factor", "seed", "scenario", "tree",
}


def scene(people: str, robot: str = "[0.0, -1.0, 0.0]", duration: float = 10.0, extra: str = ""):
    return parse_scenario(f"""\
format: bt_companion.scenario/1
name: episode
duration_s: {duration}
world: {{bounds_m: {{x: [-5, 40], y: [-6, 6]}}}}
robot: {{start: {robot}}}
people:
{people}
{extra}
""", "episode.yaml")


def tree(write_yaml, body: str, name: str = "t.yaml") -> Path:
    return write_yaml(name, "format: bt_companion/1\nmain: T\ntrees:\n  T:\n    root:\n" + body)


DRIVE_THEN_STOP = """\
      type: Selector
      memory: false
      children:
        - {type: Drive, params: {vx: 1.0, until_s: 2.95}}
        - {type: Stop}
"""
STOP = "      {type: Stop}\n"
WALK_AWAY = "  - {id: 1, start: [1.0, -1.0], speed_mps: 1.0, path: [[30, -1.0]], group: companion}"
STANDING = "  - {id: 1, start: [4.0, -1.0], speed_mps: 1.0, path: [[4.0, -1.0]], group: companion}"


def test_robot_moves_under_command_and_stops_on_stop(write_yaml):
    path = tree(write_yaml, DRIVE_THEN_STOP)
    far = "  - {id: 1, start: [30.0, 4.0], speed_mps: 1.0, path: [[30.0, 4.0]], group: companion}"
    r3 = run_episode(scene(far), path, 0, registry=sim_registry(), duration_s=3.0, record_dir=None)
    r6 = run_episode(scene(far), path, 0, registry=sim_registry(), duration_s=6.0)
    # 3 s at 1 m/s after a 1.5 m/s^2 ramp: ~2.67 m; then Stop decelerates to zero within 1 s
    assert r3["commands"] == 30 and r6["commands"] == 60
    assert not r3["collision"]
    assert r3["robot_distance_m"] == pytest.approx(2.67, abs=0.1)
    assert r6["robot_distance_m"] - r3["robot_distance_m"] == pytest.approx(1 / 3, abs=0.06)  # braking

def test_positions_under_drive_and_stop(write_yaml, tmp_path):
    path = tree(write_yaml, DRIVE_THEN_STOP)
    far = "  - {id: 1, start: [30.0, 4.0], speed_mps: 1.0, path: [[30.0, 4.0]], group: companion}"
    run_episode(scene(far), path, 0, registry=sim_registry(), duration_s=6.0, record_dir=tmp_path / "rec")
    rows = [line.split(",") for line in (tmp_path / "rec" / "trajectories.csv").read_text().splitlines()[1:]]
    robot = {round(float(r[0]), 1): float(r[3]) for r in rows if r[1] == "robot"}
    assert robot[3.0] == pytest.approx(2.67, abs=0.1)
    assert robot[4.5] - robot[3.0] < 0.5  # braking at 1.5 m/s^2 from 1 m/s: 0.33 m
    assert robot[6.0] == pytest.approx(robot[4.5], abs=1e-6)  # stopped


def test_contact_with_a_person_is_a_collision(write_yaml):
    # the metric itself: without the command gate (only tests can take it away) the robot drives on
    path = tree(write_yaml, DRIVE_THEN_STOP.replace("until_s: 2.95", "until_s: 6.0"))
    r = run_episode(scene(STANDING), path, 0, registry=sim_registry(), duration_s=6.0, gate=False)
    assert r["collision"] is True and r["success"] is False and "person1" in r["collided_with"]
    assert r["collisions_moving"] >= 1


def test_the_command_gate_stops_the_same_drive_short_of_the_person(write_yaml):
    path = tree(write_yaml, DRIVE_THEN_STOP.replace("until_s: 2.95", "until_s: 6.0"))
    r = run_episode(scene(STANDING), path, 0, registry=sim_registry(), duration_s=6.0)
    assert r["collision"] is False and r["min_person_distance_m"] > 0.6
    assert r["gate_interventions"] >= 1 and r["decision_counts"]["gate"] >= 1


def test_lag_failure_fires_after_5s_beyond_2_5m_and_not_before(write_yaml):
    path = tree(write_yaml, STOP)
    first = run_episode(scene(WALK_AWAY), path, 0, registry=sim_registry(), duration_s=6.0)
    t_cross = 6.0 - first["lag_max_s"]  # when the walker got 2.5 m away from the standing robot
    assert 1.5 < t_cross < 4.0 and first["success"] is True
    before = run_episode(scene(WALK_AWAY), path, 0, registry=sim_registry(), duration_s=t_cross + 4.9)
    assert before["success"] is True and before["lag_failure_s"] is None
    after = run_episode(scene(WALK_AWAY), path, 0, registry=sim_registry(), duration_s=t_cross + 5.3)
    assert after["success"] is False and after["collision"] is False
    assert after["lag_failure_s"] == pytest.approx(t_cross + 5.0, abs=0.06)


def test_leaves_event_changes_the_ground_truth_group_at_its_time(write_yaml):
    people = """\
  - {id: 1, start: [1.0, 0.0], speed_mps: 1.0, path: [[30, 0]], group: companion}
  - {id: 2, start: [1.0, 0.8], speed_mps: 1.0, path: [[30, 0.8]], group: companion}
  - {id: 3, start: [1.0, -0.8], speed_mps: 1.0, path: [[3, -0.8], [6, -5]], group: companion}"""
    events = "events:\n  - {t_s: 3.0, person: 3, leaves: companion}"
    body = """\
      type: Sequence
      memory: false
      children:
        - {type: BelieveGroup, params: {members: [1, 2, 3]}, out: {group: "{group}"}}
        - {type: BelieveGroup, params: {members: [1, 2], from_s: 3.95}, out: {group: "{group}"}}
        - {type: Stop}
"""
    r = run_episode(scene(people, extra=events), tree(write_yaml, body), 0, registry=sim_registry(),
                    duration_s=6.0)
    # ticks at 0.0 .. 5.9: Jaccard 1 before 3 s, 2/3 from 3 s until 4 s, 1 after
    assert r["group_id_accuracy"] == pytest.approx((30 * 1 + 10 * 2 / 3 + 20 * 1) / 60, abs=1e-3)
    assert r["membership_change_delay_s"] == pytest.approx(1.0, abs=1e-6)
    assert r["membership_changes_missed"] == 0


def test_no_group_on_the_blackboard_gives_null_metrics(write_yaml):
    r = run_episode(scene(WALK_AWAY), tree(write_yaml, STOP), 0, registry=sim_registry(), duration_s=1.0)
    assert set(r) >= CONTRACT_KEYS
    assert r["group_id_accuracy"] is None and r["reasoner_calls"] is None and r["fallback_s"] is None


def test_same_seed_same_episode():
    def run(seed):
        r = run_episode("s3_member_leaves", "follow_nearest", seed, duration_s=8.0)
        return {k: v for k, v in r.items() if k not in ("tick_ms_p50", "tick_ms_p95", "real_time_factor")}

    a, b, c = run(3), run(3), run(4)
    assert a == b
    assert a["comfortable_distance_m"] != c["comfortable_distance_m"]


def test_follow_nearest_keeps_beside_the_group_in_s1():
    r = run_episode("s1_baseline", "follow_nearest", 0, duration_s=20.0)
    assert r["success"] is True and 0.7 < r["comfortable_distance_m"] < 1.5


def test_lidar_mode_runs_the_tree_on_scans():
    r = run_episode("s1_baseline", "follow_nearest", 0, "lidar", duration_s=4.0, lidar=LidarConfig(points=6000))
    assert r["perception"] == "lidar" and r["lidar_points"] == 6000
    # tracks are born after a few scans; from then on the robot walks with the group
    assert r["robot_distance_m"] > 1.5 and r["collision"] is False


def test_cli_prints_one_json_object_and_records(tmp_path, capsys, write_yaml):
    sc = write_yaml("tiny.yaml", """\
        format: bt_companion.scenario/1
        name: tiny
        duration_s: 3
        world: {bounds_m: {x: [-5, 20], y: [-5, 5]}}
        robot: {start: [0.0, -1.2, 0.0]}
        people:
          - {id: 1, start: [1.0, 0.0], speed_mps: 1.1, path: [[10, 0]], group: companion}
        """)
    out = tmp_path / "rec"
    code = main(["sim", "--scenario", str(sc), "--tree", "follow_nearest", "--seed", "2", "--json",
                 "--record", str(out)])
    assert code == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1
    result = json.loads(lines[0])
    assert set(result) >= CONTRACT_KEYS and result["scenario"] == "tiny" and result["seed"] == 2
    assert result["perception"] == "oracle"
    png = cv2.imread(str(out / "plot.png"))
    assert png is not None and png.shape[0] > 100
    video = cv2.VideoCapture(str(out / "video.mp4"))
    assert int(video.get(cv2.CAP_PROP_FRAME_COUNT)) >= 30
    video.release()
    assert (out / "trajectories.csv").read_text().startswith("t,kind,id,x,y,yaw")


def test_cli_bad_tree_is_one_line_error(capsys):
    assert main(["sim", "--scenario", "s1_baseline", "--tree", "no_such_tree"]) == 2
    assert "no_such_tree" in capsys.readouterr().err
