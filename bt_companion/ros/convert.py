"""ROS message <-> bt_companion data, with every untrusted field checked.

Kept apart from the node so it can be tested with messages built in a test, without
a ROS graph. A message that does not make sense raises ``MessageError`` naming the
field and value; the node logs it (throttled) and drops the message.
"""

from __future__ import annotations

import contextlib
import math
from typing import Any

import numpy as np

from bt_companion.model import RobotState, VelocityCommand

_FLOAT32 = 7  # sensor_msgs/PointField.FLOAT32
_FLOAT64 = 8


class MessageError(ValueError):
    """A ROS message is malformed; the text names the field and the value."""


_UINT32_MAX = 2**32 - 1


def stamp_to_seconds(stamp: Any) -> float:
    """``builtin_interfaces/Time`` in seconds; MessageError for a value no real stamp carries."""
    try:
        t = float(stamp.sec) + 1e-9 * float(stamp.nanosec)
    except (TypeError, ValueError, OverflowError, AttributeError) as exc:
        raise MessageError(f"header.stamp: not a time ({type(exc).__name__}: {exc})") from None
    if not math.isfinite(t):
        raise MessageError(f"header.stamp: {t} is not finite")
    return t


def _uint32(value: Any, where: str) -> int:
    """A uint32 field as an int; MessageError (naming ``where``) for anything else."""
    if type(value) is int and 0 <= value <= _UINT32_MAX:  # what every real message carries: no conversion
        return value
    try:
        n = int(value)
    except (TypeError, ValueError, OverflowError) as exc:
        raise MessageError(f"{where}: {value!r} is not a uint32 ({exc})") from None
    if not 0 <= n <= _UINT32_MAX or n != value:
        raise MessageError(f"{where}: {value!r} is not a uint32 (0..{_UINT32_MAX})")
    return n


def pointcloud2_to_xyz(msg: Any, max_points: int = 2_000_000) -> np.ndarray:
    """(N, 3) float32 x, y, z of a PointCloud2; non-finite points dropped.

    Only the ``x``, ``y``, ``z`` fields are read (FLOAT32 or FLOAT64, any offset, either
    endianness), so clouds with intensity, ring or time fields work unchanged. Organised
    clouds (``height`` > 1) are read row by row at ``row_step``, so padding at the end of a
    row is skipped rather than read as points.

    Why it is written this way: a 20k-point cloud arrives 10 times a second on the sensor
    thread. Every header field is checked first (plain integers, microseconds); then the
    buffer is viewed in place and copied out once: the (N, 3) view cast with ``astype`` when
    the points are x, y, z and nothing else, else one strided copy per field (byte order and
    FLOAT64 converted in the same pass either way). An all-finite cloud, the usual one, costs
    one ``isfinite`` pass and no boolean indexing. ``benchmarks/bench_ros_convert.py`` holds
    it to at most 2x a bare numpy structured view of the same buffer, which checks nothing.
    """
    fields = {f.name: f for f in msg.fields}
    for name in ("x", "y", "z"):
        if name not in fields:
            raise MessageError(f"PointCloud2.fields: no '{name}' field (have {sorted(fields)})")
        if fields[name].datatype not in (_FLOAT32, _FLOAT64):
            raise MessageError(f"PointCloud2.fields['{name}'].datatype: {fields[name].datatype} is not FLOAT32/64")
    # uint32 on the wire; a Python-built message may still carry anything
    width, height = _uint32(msg.width, "PointCloud2.width"), _uint32(msg.height, "PointCloud2.height")
    n = width * height
    step = _uint32(msg.point_step, "PointCloud2.point_step")
    if n == 0:
        return np.zeros((0, 3), dtype=np.float32)
    if n > max_points:
        raise MessageError(f"PointCloud2: {n} points exceeds the limit of {max_points}")
    if step <= 0:
        raise MessageError(f"PointCloud2.point_step: {step} must be > 0")
    row_step = _uint32(msg.row_step, "PointCloud2.row_step")
    if row_step < width * step:
        raise MessageError(f"PointCloud2.row_step: {row_step} is less than width * point_step = {width * step}")
    try:  # bytes (rosbags, a test), array.array (rclpy), a numpy uint8 array: any buffer, never copied
        data = np.frombuffer(msg.data, dtype=np.uint8)
    except (TypeError, ValueError) as exc:
        raise MessageError(f"PointCloud2.data: not a byte buffer ({type(msg.data).__name__}: {exc})") from None
    need = (height - 1) * row_step + width * step  # the last row need not carry its padding
    if len(data) < need:
        raise MessageError(f"PointCloud2.data: {len(data)} bytes, need {need} for {n} points of {step} bytes")
    endian = ">" if msg.is_bigendian else "<"
    layout = []
    for name in ("x", "y", "z"):
        f = fields[name]
        size = 4 if f.datatype == _FLOAT32 else 8
        offset = _uint32(f.offset, f"PointCloud2.fields['{name}'].offset")
        if offset + size > step:
            raise MessageError(f"PointCloud2.fields['{name}'].offset: {offset} + {size} exceeds point_step {step}")
        layout.append((offset, size))
    (ox, sx), (oy, sy), (oz, sz) = layout
    # every view below lies inside data[:need]: offset + size <= step, rows at row_step, checked above
    wide = 8 in (sx, sy, sz)
    if step == 3 * sx and sx == sy == sz and (ox, oy, oz) == (0, sx, 2 * sx):
        # x, y, z and nothing else (the simulator's clouds): the buffer is the (N, 3) array already
        view = np.ndarray((height, width, 3), dtype=f"{endian}f{sx}", buffer=data, strides=(row_step, step, sx))
        if not wide:
            return _finite_rows(view.astype(np.float32).reshape(n, 3))
        with np.errstate(over="ignore", invalid="ignore"):  # FLOAT64 beyond float32: inf, dropped below
            return _finite_rows(view.astype(np.float32).reshape(n, 3))
    # other fields between the points (intensity, ring, time): one copy per field along the points
    # (a copy of the (N, 3) strided view would loop over 3 values at a time, 5x slower)
    out = np.empty((height, width, 3), dtype=np.float32)
    with np.errstate(over="ignore", invalid="ignore") if wide else contextlib.nullcontext():
        for i, (offset, size) in enumerate(layout):
            out[:, :, i] = np.ndarray((height, width), dtype=f"{endian}f{size}", buffer=data, offset=offset,
                                      strides=(row_step, step))
    return _finite_rows(out.reshape(n, 3))


def _finite_rows(out: np.ndarray) -> np.ndarray:
    """The rows of ``out`` whose x, y and z are finite; one pass, no copy, when all are (the usual cloud)."""
    finite = np.isfinite(out)
    if finite.all():
        return out
    return out[finite.all(axis=1)]


def odometry_to_state(msg: Any) -> RobotState:
    """Pose (yaw from the quaternion) and body-frame twist of a nav_msgs/Odometry."""
    p = msg.pose.pose.position
    q = msg.pose.pose.orientation
    v = msg.twist.twist
    values = {"pose.position.x": p.x, "pose.position.y": p.y, "orientation.x": q.x, "orientation.y": q.y,
              "orientation.z": q.z, "orientation.w": q.w, "twist.linear.x": v.linear.x,
              "twist.linear.y": v.linear.y, "twist.angular.z": v.angular.z}
    for name, value in values.items():
        if not math.isfinite(value):
            raise MessageError(f"Odometry.{name}: {value} is not finite")
    yaw = quaternion_yaw(q.x, q.y, q.z, q.w, "Odometry.pose.pose.orientation")
    return RobotState(t=stamp_to_seconds(msg.header.stamp), x=p.x, y=p.y, yaw=yaw,
                      vx=v.linear.x, vy=v.linear.y, wz=v.angular.z)


def quaternion_yaw(x: float, y: float, z: float, w: float, where: str = "quaternion") -> float:
    """Yaw (rad) of a quaternion, normalised first: drivers publish unnormalised ones.

    The yaw formula is exact only for a unit quaternion (a 90 deg rotation scaled by 2 would
    read about 127 deg); a zero-norm or non-finite quaternion has no rotation: MessageError.
    """
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm):
        raise MessageError(f"{where}: ({x}, {y}, {z}, {w}) is not finite")
    if norm < 1e-6:
        raise MessageError(f"{where}: zero quaternion ({x}, {y}, {z}, {w})")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


#: No companion robot commands more than this (m/s or rad/s); above it a value is garbage.
ABSURD_COMMAND = 10.0


def command_to_twist(cmd: VelocityCommand, twist_type: Any) -> Any:
    """A geometry_msgs/Twist of a body-frame command; MessageError for a non-finite or absurd value.

    The command gate has already zeroed and clamped what the tree sent; this refusal is the
    last line, so that no code path can put NaN or 1e9 on the wire.
    """
    for name, value in (("vx", cmd.vx), ("vy", cmd.vy), ("wz", cmd.wz)):
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise MessageError(f"VelocityCommand.{name}: {value!r} is not a number") from None
        if not math.isfinite(value):
            raise MessageError(f"VelocityCommand.{name}: {value} is not finite")
        if abs(value) > ABSURD_COMMAND:
            raise MessageError(f"VelocityCommand.{name}: {value} exceeds {ABSURD_COMMAND:g} (absurd)")
    twist = twist_type()
    twist.linear.x = float(cmd.vx)
    twist.linear.y = float(cmd.vy)
    twist.angular.z = float(cmd.wz)
    return twist


def twist_to_command(msg: Any) -> VelocityCommand:
    """The body-frame command of a geometry_msgs/Twist or TwistStamped; MessageError for a non-finite value.

    What a base (the simulator's bridge) does with what arrives on ``cmd_vel``. Values beyond
    the base's limits are not refused here: the base clips them and counts them, as a real
    driver would; a NaN has no meaning to clip, so it is an error (the base then stops).
    """
    twist = msg.twist if hasattr(msg, "twist") else msg  # TwistStamped carries the Twist in .twist
    try:
        values = {"linear.x": float(twist.linear.x), "linear.y": float(twist.linear.y),
                  "angular.z": float(twist.angular.z)}
    except (TypeError, ValueError, AttributeError) as exc:
        raise MessageError(f"Twist: not a twist ({type(exc).__name__}: {exc})") from None
    for name, value in values.items():
        if not math.isfinite(value):
            raise MessageError(f"Twist.{name}: {value} is not finite")
    return VelocityCommand(values["linear.x"], values["linear.y"], values["angular.z"])
