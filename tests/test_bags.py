"""Bags both ways: messages without rclpy, ``sim --bag``, and ``replay BAG`` through the tree.

The fast tests build messages and small bags by hand (``ros.messages``, ``sim.bag_recorder``)
and check the replay's RobotIO and clock: a message is seen when it was received, with its
own stamp, and a bad bag is one line naming the file and the topic. The slow test records an
episode with ``sim --bag`` and replays the bag with ``replay BAG --tree companion``: the group
decisions of the replay are those of the live run, on the same instants.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bt_companion.decisions import read_decisions
from bt_companion.errors import UserError
from bt_companion.io import SensorExtrinsic
from bt_companion.model import RobotState, VelocityCommand
from bt_companion.ros import bag_io, messages
from bt_companion.ros.convert import MessageError, odometry_to_state, pointcloud2_to_xyz, twist_to_command
from bt_companion.ros.typestore import deserialize, msg_type
from bt_companion.sim.bag_recorder import TOPICS, BagWriter

BIN = Path(sys.executable).parent
STOP_TREE = """
format: bt_companion/1
main: Main
trees:
  Main:
    root: {type: Stop, params: {reason: replay test}}
"""


def _round_trip(msg):
    return deserialize(messages.cdr(msg), msg.__msgtype__)


def test_messages_survive_cdr_and_read_back_as_they_were_built():
    pts = np.random.default_rng(0).normal(0, 5, (500, 3)).astype(np.float32)
    cloud = _round_trip(messages.pointcloud2(pts, 12.345678901, "lidar"))
    assert (cloud.header.stamp.sec, cloud.header.stamp.nanosec, cloud.header.frame_id) == (12, 345678901, "lidar")
    assert cloud.is_dense and cloud.point_step == 12 and not cloud.is_bigendian
    np.testing.assert_array_equal(pointcloud2_to_xyz(cloud), pts)
    state = RobotState(t=3.25, x=1.5, y=-2.0, yaw=-3.0, vx=0.4, vy=-0.1, wz=0.3)
    odom = _round_trip(messages.odometry(state))
    assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")
    back = odometry_to_state(odom)
    assert (back.t, back.x, back.y, back.vx, back.vy, back.wz) == (3.25, 1.5, -2.0, 0.4, -0.1, 0.3)
    assert back.yaw == pytest.approx(-3.0, abs=1e-12)
    cmd = VelocityCommand(0.5, -0.25, 0.125)
    assert twist_to_command(_round_trip(messages.twist(cmd))) == cmd
    stamped = _round_trip(messages.twist_stamped(cmd, 7.5))
    assert twist_to_command(stamped) == cmd and stamped.header.frame_id == "base_link"
    assert _round_trip(messages.clock(1.000000001)).clock.nanosec == 1
    tf = _round_trip(messages.transform("base_link", "lidar", 0.0, SensorExtrinsic(x=0.2, y=-0.1, z=0.45, yaw=0.3)))
    mount = messages.extrinsic_of(tf)
    assert (mount.x, mount.y, mount.z) == (0.2, -0.1, 0.45) and mount.yaw == pytest.approx(0.3)


def test_the_wire_decodes_what_rosbags_encodes():
    """rclpy (the real type support) reads the bytes the bridge publishes and the bag holds."""
    pytest.importorskip("rclpy")
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import PointCloud2

    pts = np.arange(60, dtype=np.float32).reshape(20, 3)
    cloud = deserialize_message(messages.cdr(messages.pointcloud2(pts, 2.5)), PointCloud2)
    np.testing.assert_array_equal(pointcloud2_to_xyz(cloud), pts)
    odom = deserialize_message(messages.cdr(messages.odometry(RobotState(t=1.0, x=2.0, y=3.0, yaw=0.5))), Odometry)
    assert odometry_to_state(odom).yaw == pytest.approx(0.5) and odom.child_frame_id == "base_link"


@pytest.mark.parametrize(("build", "match"), [
    (lambda: messages.stamp(-1.0), r"time -1.0: a stamp must be finite"),
    (lambda: messages.stamp(math.nan), r"time nan: a stamp must be finite"),
    (lambda: messages.pointcloud2(np.zeros((4, 2)), 0.0), r"points must be \(N, 3\), got shape \(4, 2\)"),
    (lambda: messages.odometry(RobotState(t=0.0, x=math.nan, y=0.0, yaw=0.0)), r"RobotState.x = nan"),
    (lambda: messages.twist(VelocityCommand(math.inf, 0.0, 0.0)), r"VelocityCommand.vx: inf is not finite"),
])
def test_message_builders_refuse_values_no_message_carries(build, match):
    with pytest.raises(MessageError, match=match):
        build()


def test_a_nan_command_on_the_wire_is_refused():
    twist = msg_type(messages.TWIST)(linear=msg_type("geometry_msgs/msg/Vector3")(x=math.nan, y=0.0, z=0.0),
                                     angular=msg_type("geometry_msgs/msg/Vector3")(x=0.0, y=0.0, z=0.0))
    with pytest.raises(MessageError, match=r"Twist.linear.x: nan is not finite"):
        twist_to_command(twist)


def _bag(path: Path, clouds=(), odoms=(), points_type: str | None = None, raw: dict | None = None) -> Path:
    """A bag by hand: ``clouds`` (received at, stamp, points), ``odoms`` (received at, RobotState)."""
    writer = BagWriter(path)
    for topic in ("points", "odom", "/tf_static"):
        msgtype, offered = TOPICS[topic]
        writer.add(topic, points_type if topic == "points" and points_type else msgtype, offered)
    writer.write("/tf_static", 0.0, messages.tf_message(messages.transform("base_link", "lidar", 0.0,
                                                                           SensorExtrinsic(x=0.1, z=0.5))))
    for t, stamp, pts in clouds:
        writer.write("points", t, pts if not isinstance(pts, np.ndarray) else messages.pointcloud2(pts, stamp))
    for t, state in odoms:
        writer.write("odom", t, messages.odometry(state))
    writer.close()
    return path


def test_bag_io_sees_each_message_when_it_was_received_with_its_own_stamp(tmp_path):
    a, b = np.ones((5, 3), np.float32), np.full((7, 3), 2.0, np.float32)
    path = _bag(tmp_path / "bag", clouds=[(0.1, 0.08, a), (0.2, 0.18, b)],
                odoms=[(t, RobotState(t=t - 0.01 if t else 0.0, x=t, y=0.0, yaw=0.0)) for t in (0.0, 0.05, 0.15, 0.25)])
    bag = bag_io.open_bag(path)
    try:
        assert bag_io.mount_of(bag, "lidar", "base_link") == SensorExtrinsic(x=0.1, z=0.5)
        io = bag_io.BagIO(bag, SensorExtrinsic())
        clock = bag_io.BagClock(io)
        fired: list[float] = []
        clock.every(0.05, lambda: fired.append(clock.now()))
        frame = io.read()
        assert clock.now() == 0.0 and frame.points is None and frame.robot.x == 0.0
        clock.sleep_until(0.0999)
        assert io.read().points is None and io.read().robot.x == 0.05  # the cloud comes at 0.1, not before
        clock.sleep_until(0.1)
        frame = io.read()
        assert frame.points.shape == (5, 3) and frame.points_t == pytest.approx(0.08) and frame.t == 0.1  # its stamp
        clock.sleep_until(0.3)
        frame = io.read()
        assert frame.points.shape == (7, 3) and frame.points_t == pytest.approx(0.18) and frame.robot.x == 0.25
        assert frame.robot.t == pytest.approx(0.24)
        assert fired == pytest.approx([0.05, 0.1, 0.15, 0.2, 0.25, 0.3])
        assert io.received == {"points": 2, "odom": 4, "cmd_vel": 0} and not io.dropped.counts
        io.command(VelocityCommand(0.3, 0.0, 0.0))
        assert io.commands == [(0.3, VelocityCommand(0.3, 0.0, 0.0))]
    finally:
        bag.close()


def test_a_cloud_the_node_would_drop_is_dropped_and_counted(tmp_path):
    broken = messages.pointcloud2(np.ones((10, 3), np.float32), 0.1)
    broken.row_step = 60  # less than width * point_step: a driver bug
    path = _bag(tmp_path / "bag", clouds=[(0.1, 0.1, broken), (0.2, 0.2, np.ones((3, 3), np.float32))],
                odoms=[(0.0, RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0))])
    bag = bag_io.open_bag(path)
    try:
        io = bag_io.BagIO(bag, SensorExtrinsic())
        clock = bag_io.BagClock(io)
        clock.sleep_until(0.15)
        assert io.read().points is None
        clock.sleep_until(0.2)
        assert io.read().points.shape == (3, 3)
        assert io.dropped.counts == {"/points": 1}
        assert io.dropped.first["/points"].startswith("PointCloud2.row_step: 60 is less than")
    finally:
        bag.close()


def test_bad_bags_are_one_line_errors_naming_the_file_and_the_topic(tmp_path, write_yaml):
    from bt_companion.commands.replay import replay_bag

    tree = str(write_yaml("stop.yaml", STOP_TREE))
    good = _bag(tmp_path / "good", clouds=[(0.1, 0.1, np.ones((3, 3), np.float32))],
                odoms=[(0.0, RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0))])
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    (tmp_path / "nobag").mkdir()
    mcap = next(good.glob("*.mcap"))
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(mcap.read_bytes()[: mcap.stat().st_size * 2 // 3])
    wrong = _bag(tmp_path / "wrong", clouds=[(0.1, 0.1, messages.odometry(RobotState(t=0.1, x=0, y=0, yaw=0)))],
                 odoms=[(0.0, RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0))], points_type=messages.ODOMETRY)
    cases = [
        (tmp_path / "absent", {}, r"absent: no such bag$"),
        (tmp_path / "junk.mcap", {}, r"junk\.mcap: cannot be read as a rosbag2, truncated or not a bag \("),
        (tmp_path / "nobag", {}, r"nobag: not a rosbag2 \(a directory with metadata\.yaml"),
        (cut, {}, r"cut\.mcap: cannot be read as a rosbag2, truncated or not a bag"),
        (good, {"points_topic": "scan"}, r"good: no topic '/scan' \(topics: /odom, /points, /tf_static\); "
                                         r"name it with --points-topic$"),
        (good, {"odom_topic": "/points"}, r"good: topic '/points' is sensor_msgs/msg/PointCloud2, not "
                                          r"nav_msgs/msg/Odometry$"),
        (wrong, {}, r"wrong: topic '/points' is nav_msgs/msg/Odometry, not sensor_msgs/msg/PointCloud2$"),
    ]
    for path, flags, match in cases:
        with pytest.raises(UserError, match=match) as err:
            replay_bag(path, tree=tree, out=tmp_path / "out", **flags)
        assert "\n" not in str(err.value)
    (tmp_path / "inside").mkdir()
    (tmp_path / "inside" / "ep.mcap").write_bytes(mcap.read_bytes())
    with pytest.raises(UserError, match=r"to read its storage file alone, name it: .*inside/ep\.mcap$"):
        replay_bag(tmp_path / "inside", tree=tree, out=tmp_path / "out")
    result = replay_bag(tmp_path / "inside" / "ep.mcap", tree=tree, out=tmp_path / "out")  # the file alone reads
    assert result["ticks"] == 1 and result["mount"] == "/tf_static base_link -> lidar"


def test_sim_bag_refuses_what_it_cannot_record(tmp_path, capsys):
    from bt_companion.cli import main

    (tmp_path / "taken").mkdir()
    assert main(["sim", "--scenario", "s1_baseline", "--tree", "companion", "--bag", str(tmp_path / "taken")]) == 2
    assert capsys.readouterr().err.strip().endswith("taken: exists already; a bag is written into a new directory")
    assert main(["sim", "--scenario", "s1_baseline", "--tree", "companion", "--perception", "oracle",
                 "--bag", str(tmp_path / "new")]) == 2
    assert "--bag records the LiDAR: --perception oracle has none" in capsys.readouterr().err
    assert not (tmp_path / "new").exists()


def _group_records(entries: list[dict]) -> list[dict]:
    """Who is in the group, when: the group question's lines and the membership changes, without timings."""
    keep = ("t", "kind", "question", "members", "reason", "source", "change", "ids", "seen_t", "scene_t")
    return [{k: e[k] for k in keep if k in e} for e in entries
            if e.get("question") == "group" or e["kind"] == "membership"]


@pytest.mark.slow
def test_a_recorded_episode_replays_to_the_same_group_decisions_on_the_same_frames(tmp_path):
    bag, live = tmp_path / "episode", tmp_path / "live.jsonl"
    run = subprocess.run([str(BIN / "bt-companion"), "sim", "--scenario", "s3_member_leaves", "--tree", "companion",
                          "--seed", "2", "--duration-s", "20", "--bag", str(bag), "--decisions", str(live), "--json"],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    counts = result["bag_messages"]
    assert counts["/points"] == counts["/odom"] == 201 and counts["/cmd_vel"] >= 200  # 10 Hz from t = 0 to 20 s
    assert counts["/tf_static"] == 1 and counts["/diagnostics"] == 20 and counts["/markers"] == 200

    meta = (bag / "metadata.yaml").read_text()
    assert "version: 9" in meta and "storage_identifier: mcap" in meta and "reliability: best_effort" in meta
    assert "bt_companion.scenario: s3_member_leaves" in meta and "durability: transient_local" in meta

    out = tmp_path / "replay"
    rep = subprocess.run([str(BIN / "bt-companion"), "replay", str(bag), "--tree", "companion", "--out", str(out),
                          "--json"], capture_output=True, text=True, timeout=600)
    assert rep.returncode == 0, rep.stderr
    summary = json.loads(rep.stdout)
    assert summary["ticks"] == 200 and summary["mount"] == "/tf_static base_link -> lidar" and not summary["dropped"]

    recorded = _group_records(read_decisions(live)[1:])
    replayed = _group_records(read_decisions(out / "decisions.jsonl")[1:])
    assert any(e["kind"] == "membership" and e["change"] == "left" for e in recorded)  # member 3 leaves at 14 s
    assert sum(e["kind"] == "answer" for e in recorded) >= 20
    assert replayed == recorded

    rows = (out / "commands.csv").read_text().splitlines()
    assert rows[0] == "t,vx,vy,wz" and len(rows) - 1 == summary["command_count"] >= 200
    moving = [float(r.split(",")[1]) for r in rows[1:]]
    assert max(moving) > 0.5  # the tree drove on with its group
    import cv2

    plot = cv2.imread(str(out / "plot.png"))
    assert plot is not None and plot.shape == (760, 1500, 3)
