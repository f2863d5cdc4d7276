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
