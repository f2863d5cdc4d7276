"""Moving a LiDAR cloud from the sensor frame to odom.

The base moves on flat ground, so the transform is planar (robot pose + mount yaw and
offset) plus the mount height: odom z is height above the ground, which is what the
detector's ground cut and height gates are written in.
"""

from __future__ import annotations

import math

import numpy as np

from bt_companion.io import SensorExtrinsic, sensor_pose_in_odom
from bt_companion.model import Pose2D, RobotState


def sensor_to_odom(
    points: np.ndarray, robot: RobotState | Pose2D, extrinsic: SensorExtrinsic
) -> tuple[np.ndarray, Pose2D]:
    """Return the cloud in odom (float32, same rows, NaN kept) and the sensor's pose in odom.

    Raises ValueError when ``points`` is not an (N, 3) (or wider) array, because a
    transposed or flat cloud would otherwise turn into plausible-looking garbage.
    """
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise ValueError(f"point cloud must be an (N, 3) array, got shape {pts.shape}")
    sensor = sensor_pose_in_odom(robot, extrinsic)
    c, s = math.cos(sensor.yaw), math.sin(sensor.yaw)
    out = np.empty((pts.shape[0], 3), dtype=np.float32)
    x = pts[:, 0].astype(np.float32, copy=False)
    y = pts[:, 1].astype(np.float32, copy=False)
    with np.errstate(invalid="ignore"):  # inf rows turn into NaN rows; the detector drops them
        out[:, 0] = c * x - s * y + sensor.x
        out[:, 1] = s * x + c * y + sensor.y
    out[:, 2] = pts[:, 2] + extrinsic.z
    return out, sensor
