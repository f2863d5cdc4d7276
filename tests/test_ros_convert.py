"""ROS message conversion: real sensor_msgs/nav_msgs messages, good and malformed."""

from __future__ import annotations

import math

import numpy as np
import pytest

sensor_msgs = pytest.importorskip("sensor_msgs.msg")
nav_msgs = pytest.importorskip("nav_msgs.msg")
geometry_msgs = pytest.importorskip("geometry_msgs.msg")

from bt_companion.model import VelocityCommand  # noqa: E402
from bt_companion.ros.convert import (  # noqa: E402
    MessageError,
    command_to_twist,
    odometry_to_state,
    pointcloud2_to_xyz,
)


def _cloud(points: np.ndarray, *, extra_intensity: bool = True, bigendian: bool = False):
    PointField = sensor_msgs.PointField  # noqa: N806
    fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1) for i, n in enumerate("xyz")]
    dtype = [("x", "f4"), ("y", "f4"), ("z", "f4")]
    if extra_intensity:
        fields.append(PointField(name="intensity", offset=12, datatype=PointField.FLOAT32, count=1))
        dtype.append(("intensity", "f4"))
    arr = np.zeros(len(points), dtype=np.dtype(dtype).newbyteorder(">" if bigendian else "<"))
    arr["x"], arr["y"], arr["z"] = points[:, 0], points[:, 1], points[:, 2]
    msg = sensor_msgs.PointCloud2()
    msg.height, msg.width = 1, len(points)
    msg.fields = fields
    msg.is_bigendian = bigendian
    msg.point_step = arr.dtype.itemsize
    msg.row_step = msg.point_step * len(points)
    msg.data = arr.tobytes()
    msg.is_dense = False
    return msg


@pytest.mark.parametrize("bigendian", [False, True])
def test_pointcloud_round_trip_drops_non_finite(bigendian):
    pts = np.array([[1, 2, 3], [np.nan, 0, 0], [4, 5, np.inf], [-1, -2, 0.5]], dtype=np.float32)
    out = pointcloud2_to_xyz(_cloud(pts, bigendian=bigendian))
    assert out.dtype == np.float32 and out.shape == (2, 3)
    np.testing.assert_allclose(out, [[1, 2, 3], [-1, -2, 0.5]])


def test_empty_and_malformed_clouds():
    assert pointcloud2_to_xyz(_cloud(np.zeros((0, 3), np.float32))).shape == (0, 3)
    msg = _cloud(np.ones((10, 3), np.float32))
    msg.data = msg.data[:-8]
    with pytest.raises(MessageError, match=r"PointCloud2.data: 152 bytes, need 160"):
        pointcloud2_to_xyz(msg)
    msg = _cloud(np.ones((3, 3), np.float32))
    msg.fields = [f for f in msg.fields if f.name != "z"]
    with pytest.raises(MessageError, match="no 'z' field"):
        pointcloud2_to_xyz(msg)
    with pytest.raises(MessageError, match="exceeds the limit"):
        pointcloud2_to_xyz(_cloud(np.ones((50, 3), np.float32)), max_points=10)


def test_odometry_yaw_and_nan_refused():
    msg = nav_msgs.Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 500_000_000
    msg.pose.pose.position.x, msg.pose.pose.position.y = 1.0, -2.0
    yaw = 0.7
    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    msg.twist.twist.linear.x = 0.4
    state = odometry_to_state(msg)
    assert state.t == pytest.approx(12.5) and state.yaw == pytest.approx(yaw) and state.vx == pytest.approx(0.4)
    msg.pose.pose.position.x = float("nan")
    with pytest.raises(MessageError, match=r"Odometry.pose.position.x: nan is not finite"):
        odometry_to_state(msg)


def test_command_to_twist():
    twist = command_to_twist(VelocityCommand(0.5, -0.2, 0.3), geometry_msgs.Twist)
    assert (twist.linear.x, twist.linear.y, twist.angular.z) == pytest.approx((0.5, -0.2, 0.3))


def test_reasoner_parameter_aliases_the_vlm_profile():
    from bt_companion.errors import UserError
    from bt_companion.ros.companion_node import _alias_vlm_profile

    config = {"reasoners": {"local": {"backend": "openai", "base_url": "http://127.0.0.1:8000/v1", "model": "m"}}}
    assert _alias_vlm_profile(config, "local", "run.yaml")["reasoners"]["vlm"]["model"] == "m"
    assert _alias_vlm_profile({}, "offline", "")["reasoners"]["vlm"] == {"backend": "geometric"}
    assert _alias_vlm_profile(config, "", "run.yaml") is config
    with pytest.raises(UserError, match=r"reasoner .cloud. is not a profile of run\.yaml; profiles: local"):
        _alias_vlm_profile(config, "cloud", "run.yaml")


def test_fallback_in_force_for_diagnostics():
    from bt_companion.ros.companion_node import fallback_in_force

    assert fallback_in_force(None, None) == "none"
    assert fallback_in_force({"fallback": {}, "sources": {"group": "vlm:openai"}}, "vlm:openai") == "none"
    stats = {"fallback": {"group": True}, "sources": {"group": "geometric (fallback: transport)"}}
    assert fallback_in_force(stats, "fixed") == "group: geometric (fallback: transport); cell: fixed cell"


def _organised(points: np.ndarray, padding: int):
    """An organised cloud (rows x cols x 3) whose rows are padded with ``padding`` junk bytes."""
    rows, cols, _ = points.shape
    PointField = sensor_msgs.PointField  # noqa: N806
    msg = sensor_msgs.PointCloud2()
    msg.height, msg.width = rows, cols
    msg.fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1) for i, n in enumerate("xyz")]
    msg.is_bigendian = False
    msg.point_step = 16  # x, y, z and 4 bytes of something else
    msg.row_step = msg.point_step * cols + padding
    data = bytearray()
    for r in range(rows):
        for c in range(cols):
            data += points[r, c].astype("<f4").tobytes() + b"\xff\xff\xff\x7f"
        data += b"\x01" * padding  # row padding: must never be read as points
    msg.data = bytes(data)
    return msg


def test_organised_cloud_with_row_padding_is_read_row_by_row():
    pts = np.arange(2 * 3 * 3, dtype=np.float32).reshape(2, 3, 3)
    out = pointcloud2_to_xyz(_organised(pts, padding=12))
    np.testing.assert_array_equal(out, pts.reshape(-1, 3))
    np.testing.assert_array_equal(pointcloud2_to_xyz(_organised(pts, padding=0)), pts.reshape(-1, 3))
    short = _organised(pts, padding=12)
    short.data = short.data[:-(12 + 17)]  # the last row's padding may be absent, its points may not
    with pytest.raises(MessageError, match=r"PointCloud2.data: .* bytes, need"):
        pointcloud2_to_xyz(short)
    bad = _organised(pts, padding=0)
    bad.row_step = 20
    with pytest.raises(MessageError, match=r"PointCloud2.row_step: 20 is less than width \* point_step = 48"):
        pointcloud2_to_xyz(bad)
    negative = _organised(pts, padding=0)
    negative.height = -1  # found by fuzzing: a Python-built message need not respect uint32
    with pytest.raises(MessageError, match=r"PointCloud2.height: -1 is not a uint32"):
        pointcloud2_to_xyz(negative)
    huge = _organised(pts, padding=0)
    huge.row_step = 1e308  # found by fuzzing (10,000 inputs): an OverflowError before
    with pytest.raises(MessageError, match=r"PointCloud2.row_step: 1e\+308 is not a uint32"):
        pointcloud2_to_xyz(huge)
    trimmed = _organised(pts, padding=12)
    trimmed.data = trimmed.data[:-12]  # without the last row's padding: still whole
    np.testing.assert_array_equal(pointcloud2_to_xyz(trimmed), pts.reshape(-1, 3))


def _odom_with_quaternion(x: float, y: float, z: float, w: float):
    msg = nav_msgs.Odometry()
    q = msg.pose.pose.orientation
    q.x, q.y, q.z, q.w = x, y, z, w
    return msg


def test_quaternion_is_normalised_before_yaw():
    s = math.sin(math.pi / 4)
    assert odometry_to_state(_odom_with_quaternion(0, 0, s, s)).yaw == pytest.approx(math.pi / 2)
    assert odometry_to_state(_odom_with_quaternion(0, 0, 2 * s, 2 * s)).yaw == pytest.approx(math.pi / 2)
    assert odometry_to_state(_odom_with_quaternion(0, 0, 0.0, 0.3)).yaw == pytest.approx(0.0)
    with pytest.raises(MessageError, match="zero quaternion"):
        odometry_to_state(_odom_with_quaternion(0, 0, 0, 0))
    with pytest.raises(MessageError, match=r"orientation.z: nan is not finite"):
        odometry_to_state(_odom_with_quaternion(0, 0, math.nan, 1.0))


@pytest.mark.parametrize("sec", [10**400, float("nan"), "soon"])
def test_a_stamp_no_real_message_carries_is_a_message_error(sec):
    from types import SimpleNamespace

    from bt_companion.ros.convert import stamp_to_seconds

    # found by fuzzing (10,000 inputs): a 400-digit sec was an OverflowError before
    with pytest.raises(MessageError, match=r"header.stamp: "):
        stamp_to_seconds(SimpleNamespace(sec=sec, nanosec=0))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e9, -11.0])
def test_twist_refuses_non_finite_or_absurd_values(bad):
    for cmd in (VelocityCommand(bad, 0.0, 0.0), VelocityCommand(0.0, bad, 0.0), VelocityCommand(0.0, 0.0, bad)):
        with pytest.raises(MessageError, match=r"VelocityCommand\.(vx|vy|wz): .*(not finite|absurd)"):
            command_to_twist(cmd, geometry_msgs.Twist)


def test_nan_and_1e9_never_reach_the_wire_through_the_node_io():
    """RosRobotIO behind the gate, with a fake node: what is published is finite and within limits."""
    from bt_companion.clock import ManualClock
    from bt_companion.control.gate import gate_io
    from bt_companion.io import SensorExtrinsic
    from bt_companion.ros.companion_node import RosRobotIO

    class _Pub:
        def __init__(self) -> None:
            self.sent: list = []

        def publish(self, msg) -> None:
            self.sent.append(msg)

    class _Now:
        def __init__(self, clock) -> None:
            self.nanoseconds = int(clock.now() * 1e9)

    class _Node:
        def __init__(self, clock) -> None:
            self.pub = _Pub()
            self._clock = clock

        def create_publisher(self, *args):
            return self.pub

        def create_subscription(self, *args):
            return None

        def get_clock(self):
            clock = self._clock
            return type("C", (), {"now": lambda _self: _Now(clock)})()

        def get_logger(self):
            return type("L", (), {"warning": lambda *a, **k: None, "error": lambda *a, **k: None})()

    clock = ManualClock(10.0)
    node = _Node(clock)
    ros_io = RosRobotIO(node, SensorExtrinsic())
    odom = nav_msgs.Odometry()
    odom.header.stamp.sec = 10
    odom.pose.pose.orientation.w = 1.0
    ros_io._on_odom(odom)
    cloud = _cloud(np.array([[5.0, 0.0, 0.5]], dtype=np.float32))
    cloud.header.stamp.sec = 10
    ros_io._on_points(cloud)
    io = gate_io(ros_io, {}, clock)
    io.read()
    for value in (math.nan, 1e9, -1e9, math.inf):
        io.command(VelocityCommand(value, value, value))
        clock.advance(0.1)
        io.on_tick()
    twists = node.pub.sent
    assert len(twists) == 4
    for t in twists:
        values = (t.linear.x, t.linear.y, t.angular.z)
        assert all(math.isfinite(v) and abs(v) <= 1.6 for v in values)
    # and odometry stamped 0.2 s in the future is stale: zero goes out
    odom.header.stamp.sec, odom.header.stamp.nanosec = 10, 600_000_000
    ros_io._on_odom(odom)
    io.read()
    io.command(VelocityCommand(0.5, 0.0, 0.0))
    assert node.pub.sent[-1].linear.x == 0.0 and io.gate.events[-1].kind == "stale"
    # a value the converter refuses is published as zero, never as it came
    ros_io.command(VelocityCommand(math.nan, 0.0, 0.0))
    assert node.pub.sent[-1].linear.x == 0.0


def _layout_cloud(points: np.ndarray, *, order: str, big: bool, wide: str, pad: int, rows: int):
    """A cloud of ``points`` in an arbitrary layout: fields in ``order`` with an intensity between,
    ``wide`` the FLOAT64 fields, ``pad`` junk bytes after each row of an organised cloud."""
    from types import SimpleNamespace

    end = ">" if big else "<"
    offsets, cursor, formats = {}, 0, {}
    for name in order:
        size = 8 if name in wide else 4
        offsets[name], formats[name], cursor = cursor, f"{end}f{size}", cursor + size
        if name == order[0]:
            cursor += 4  # an intensity field between the first and the second
    step = cursor + 2  # and two bytes of something at the end of each point
    cols = len(points) // rows
    data = bytearray(b"\xab" * (rows * (cols * step + pad)))
    for k, p in enumerate(points):
        r, c = divmod(k, cols)
        base = r * (cols * step + pad) + c * step
        for name, value in zip("xyz", p, strict=True):
            raw = np.array(value, dtype=formats[name]).tobytes()
            data[base + offsets[name]:base + offsets[name] + len(raw)] = raw
    fields = [SimpleNamespace(name=n, offset=offsets[n], datatype=8 if n in wide else 7, count=1) for n in order]
    return SimpleNamespace(height=rows, width=cols, fields=fields, is_bigendian=big, point_step=step,
                           row_step=cols * step + pad, data=bytes(data), is_dense=False)


@pytest.mark.parametrize("order", ["xyz", "zyx", "yxz"])
@pytest.mark.parametrize("big", [False, True])
@pytest.mark.parametrize("wide", ["", "xyz", "y"])
@pytest.mark.parametrize(("pad", "rows"), [(0, 1), (6, 3)])
def test_every_layout_reads_the_same_points(order, big, wide, pad, rows):
    """Any field order, byte order, FLOAT32/64 mix and row padding: the points as written, non-finite dropped."""
    rng = np.random.default_rng(len(order) + 7 * big + 13 * len(wide) + pad)
    pts = rng.uniform(-30, 30, (12, 3)).astype(np.float32)
    pts[4, 1] = np.nan
    pts[9, 2] = -np.inf
    out = pointcloud2_to_xyz(_layout_cloud(pts, order=order, big=big, wide=wide, pad=pad, rows=rows))
    keep = np.isfinite(pts).all(axis=1)
    assert out.dtype == np.float32 and out.flags.c_contiguous and out.shape == (int(keep.sum()), 3)
    np.testing.assert_array_equal(out, pts[keep])


def test_the_sim_layout_fast_path_matches_and_owns_its_data():
    """x, y, z only (the bridge's clouds): same points, in either byte order and width, never a view of the message."""
    from types import SimpleNamespace

    pts = np.arange(30, dtype=np.float32).reshape(10, 3) - 7.5
    for dtype, big in (("<f4", False), (">f4", True), ("<f8", False), (">f8", True)):
        raw = bytearray(pts.astype(dtype).tobytes())
        size = np.dtype(dtype).itemsize
        fields = [SimpleNamespace(name=n, offset=size * i, datatype=7 if size == 4 else 8, count=1)
                  for i, n in enumerate("xyz")]
        msg = SimpleNamespace(height=1, width=10, fields=fields, is_bigendian=big, point_step=3 * size,
                              row_step=30 * size, data=raw, is_dense=True)
        out = pointcloud2_to_xyz(msg)
        np.testing.assert_array_equal(out, pts)
        raw[:] = b"\x00" * len(raw)  # the driver reuses its buffer: what was read must not change
        np.testing.assert_array_equal(out, pts)


def test_float64_beyond_float32_is_dropped_quietly_and_data_must_be_bytes(recwarn):
    from types import SimpleNamespace

    fields = [SimpleNamespace(name=n, offset=8 * i, datatype=8, count=1) for i, n in enumerate("xyz")]
    msg = SimpleNamespace(height=1, width=2, fields=fields, is_bigendian=False, point_step=24, row_step=48,
                          data=np.array([[1e300, 0, 0], [1.0, 2.0, 3.0]], dtype="<f8").tobytes(), is_dense=True)
    np.testing.assert_array_equal(pointcloud2_to_xyz(msg), [[1.0, 2.0, 3.0]])
    assert not [w for w in recwarn if "overflow" in str(w.message)]
    msg.data = [0] * 48
    with pytest.raises(MessageError, match=r"PointCloud2.data: not a byte buffer \(list"):
        pointcloud2_to_xyz(msg)
