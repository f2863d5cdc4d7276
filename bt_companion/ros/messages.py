"""ROS 2 messages of the robot's data, built without rclpy (rosbags' Jazzy types), and read back.

Why without rclpy: the simulator's bridge puts these messages on the wire (rclpy publishes
their CDR bytes, ``typestore.serialize``) and ``sim --bag`` writes the same ones into a
rosbag2, which needs no ROS at all. One builder per message, so what a bag holds and what the
node under test receives are the same bytes.

Conventions (REP 103, REP 105): the base is ``base_link``, odometry is in ``odom`` with the
twist in the base's frame, the LiDAR cloud is in the sensor's own frame (``lidar``) with x, y,
z FLOAT32 little-endian and dense, stamps are the data's time. Readers of the other direction
live in ``convert.py`` (``pointcloud2_to_xyz``, ``odometry_to_state``, ``twist_to_command``):
they take any object with the message's attributes, rclpy's or rosbags'.

Times are seconds (float) in bt_companion and ``builtin_interfaces/Time`` on the wire;
:func:`to_ns` is the one rounding between them (to the nanosecond), so a stamp written and
read back is the same instant to 1 ns.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from bt_companion.io import SensorExtrinsic
from bt_companion.model import RobotState, VelocityCommand
from bt_companion.ros.convert import MessageError, command_to_twist, quaternion_yaw
from bt_companion.ros.typestore import msg_type, serialize

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
ODOMETRY = "nav_msgs/msg/Odometry"
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
CLOCK = "rosgraph_msgs/msg/Clock"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"

ODOM_FRAME = "odom"
BASE_FRAME = "base_link"
LIDAR_FRAME = "lidar"

_FLOAT32 = 7  # sensor_msgs/PointField.FLOAT32
_INT32_MAX = 2**31 - 1


def to_ns(t: float) -> int:
    """Seconds to integer nanoseconds (rounded); MessageError for a time no stamp can carry."""
    if not math.isfinite(t) or t < 0 or t > _INT32_MAX:
        raise MessageError(f"time {t!r}: a stamp must be finite and within 0..{_INT32_MAX} s")
    return round(t * 1e9)


def stamp(t: float) -> Any:
    """``builtin_interfaces/Time`` of ``t`` seconds."""
    sec, nanosec = divmod(to_ns(t), 1_000_000_000)
    return msg_type("builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec)


def header(t: float, frame_id: str) -> Any:
    """``std_msgs/Header`` stamped ``t`` in ``frame_id``."""
    return msg_type("std_msgs/msg/Header")(stamp=stamp(t), frame_id=frame_id)


def clock(t: float) -> Any:
    """``rosgraph_msgs/Clock``: what a simulator publishes on ``/clock`` for ``use_sim_time``."""
    return msg_type(CLOCK)(clock=stamp(t))


def pointcloud2(points: np.ndarray, t: float, frame_id: str = LIDAR_FRAME) -> Any:
    """An unorganised ``sensor_msgs/PointCloud2`` of an (N, 3) cloud: x, y, z FLOAT32 little-endian.

    ``is_dense`` says whether every point is finite (a consumer may then skip its own check).
    """
    xyz = np.ascontiguousarray(points, dtype="<f4")
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise MessageError(f"PointCloud2: points must be (N, 3), got shape {np.shape(points)}")
    field = msg_type("sensor_msgs/msg/PointField")
    n = len(xyz)
    return msg_type(POINTCLOUD2)(
        header=header(t, frame_id), height=1, width=n,
        fields=[field(name=name, offset=4 * i, datatype=_FLOAT32, count=1) for i, name in enumerate("xyz")],
        is_bigendian=False, point_step=12, row_step=12 * n, data=xyz.view(np.uint8).reshape(-1),
        is_dense=bool(np.isfinite(xyz).all()))


def quaternion(yaw: float) -> Any:
    """``geometry_msgs/Quaternion`` of a rotation by ``yaw`` about z."""
    return msg_type("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))


def _vector3(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    return msg_type("geometry_msgs/msg/Vector3")(x=float(x), y=float(y), z=float(z))


def odometry(state: RobotState, frame_id: str = ODOM_FRAME, child_frame_id: str = BASE_FRAME) -> Any:
    """``nav_msgs/Odometry`` of a RobotState: pose in ``odom``, body-frame twist, stamped ``state.t``.

    The covariances are left zero ("unknown" is -1 on the diagonal by convention; zero says
    the simulator's odometry has no modelled uncertainty, which is what it reports).
    """
    for name in ("x", "y", "yaw", "vx", "vy", "wz"):
        if not math.isfinite(getattr(state, name)):
            raise MessageError(f"Odometry: RobotState.{name} = {getattr(state, name)} is not finite")
    pose = msg_type("geometry_msgs/msg/Pose")(position=msg_type("geometry_msgs/msg/Point")(x=float(state.x),
                                                                                          y=float(state.y), z=0.0),
                                             orientation=quaternion(state.yaw))
    twist = msg_type(TWIST)(linear=_vector3(state.vx, state.vy), angular=_vector3(z=state.wz))
    return msg_type(ODOMETRY)(
        header=header(state.t, frame_id), child_frame_id=child_frame_id,
        pose=msg_type("geometry_msgs/msg/PoseWithCovariance")(pose=pose, covariance=np.zeros(36)),
        twist=msg_type("geometry_msgs/msg/TwistWithCovariance")(twist=twist, covariance=np.zeros(36)))


def twist(cmd: VelocityCommand) -> Any:
    """``geometry_msgs/Twist`` of a body-frame command, with ``convert.command_to_twist``'s refusals."""
    return command_to_twist(cmd, lambda: msg_type(TWIST)(linear=_vector3(), angular=_vector3()))


def twist_stamped(cmd: VelocityCommand, t: float, frame_id: str = BASE_FRAME) -> Any:
    """``geometry_msgs/TwistStamped`` (what Jazzy's ros2_control diff-drive controller takes)."""
    return msg_type(TWIST_STAMPED)(header=header(t, frame_id), twist=twist(cmd))


def transform(parent: str, child: str, t: float, extrinsic: SensorExtrinsic | None = None, *,
              x: float = 0.0, y: float = 0.0, z: float = 0.0, yaw: float = 0.0) -> Any:
    """``geometry_msgs/TransformStamped`` of ``child`` in ``parent``: a planar pose and a height.

    With ``extrinsic`` the pose is the sensor mount's (base_link -> lidar).
    """
    if extrinsic is not None:
        x, y, z, yaw = extrinsic.x, extrinsic.y, extrinsic.z, extrinsic.yaw
    tf = msg_type("geometry_msgs/msg/Transform")(translation=_vector3(x, y, z), rotation=quaternion(yaw))
    return msg_type("geometry_msgs/msg/TransformStamped")(header=header(t, parent), child_frame_id=child,
                                                          transform=tf)


def tf_message(*transforms: Any) -> Any:
    """``tf2_msgs/TFMessage`` (what ``/tf`` and ``/tf_static`` carry)."""
    return msg_type(TF_MESSAGE)(transforms=list(transforms))


def extrinsic_of(tf: Any) -> SensorExtrinsic:
    """The sensor mount of a base -> sensor ``TransformStamped`` (x, y, z and the yaw; MessageError if not finite).

    A bt_companion extrinsic is planar (a LiDAR mounted level): roll and pitch are not kept.
    """
    tr, q = tf.transform.translation, tf.transform.rotation
    for name, value in (("x", tr.x), ("y", tr.y), ("z", tr.z)):
        if not math.isfinite(value):
            raise MessageError(f"TransformStamped.transform.translation.{name}: {value} is not finite")
    yaw = quaternion_yaw(q.x, q.y, q.z, q.w, "TransformStamped.transform.rotation")
    return SensorExtrinsic(x=float(tr.x), y=float(tr.y), z=float(tr.z), yaw=yaw)


def cdr(msg: Any) -> bytes:
    """The CDR bytes of a message built here (its type from ``__msgtype__``), for the wire and for bags."""
    return serialize(msg, msg.__msgtype__)


__all__ = ["BASE_FRAME", "CLOCK", "LIDAR_FRAME", "ODOMETRY", "ODOM_FRAME", "POINTCLOUD2", "TF_MESSAGE", "TWIST",
           "TWIST_STAMPED", "cdr", "clock", "extrinsic_of", "header", "odometry", "pointcloud2", "quaternion",
           "stamp", "tf_message", "to_ns", "transform", "twist", "twist_stamped"]
