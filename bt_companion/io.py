"""The RobotIO protocol: the only door between a behaviour tree and a robot.

Both backends implement it: the pybullet simulator (``bt_companion.sim``) and the
rclpy node (``bt_companion.ros``). Skills reach it only through
``context.io``, so the same tree runs unchanged in the sim and on the robot.

``read()`` returns the newest sensor data without blocking; ``command()`` sends a
body-frame velocity and returns at once. Neither reads the wall clock: time stamps
come from the backend's clock (sim time or ROS time).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from bt_companion.model import Pose2D, RobotState, Track, VelocityCommand


@dataclass(frozen=True)
class SensorExtrinsic:
    """Where the LiDAR sits on the base: planar offset, height and yaw (metres, rad)."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.4
    yaw: float = 0.0


@dataclass(frozen=True)
class SensorFrame:
    """One read of the robot's sensors.

    ``points`` is an (N, 3) float32 cloud in the sensor frame, or None when no scan is
    available (oracle mode). ``points_t`` is the scan's time stamp (scans arrive at
    10 Hz while ticks may be faster). ``tracks`` is filled only in the sim's
    ``oracle`` perception mode (noisy ground-truth tracks); ``obstacles`` likewise
    holds ground-truth obstacle points (K, 2) in odom in oracle mode. ``mode`` says
    which of them made this frame ("lidar", "oracle" or "ros").
    """

    t: float
    robot: RobotState
    points: np.ndarray | None = None
    points_t: float | None = None
    extrinsic: SensorExtrinsic = field(default_factory=SensorExtrinsic)
    tracks: tuple[Track, ...] | None = None
    obstacles: np.ndarray | None = None
    mode: str = "lidar"

    @property
    def stamp(self) -> float:
        """Time of the oldest data this frame carries: odometry, and the scan when there is one.

        ``t`` is when the frame was read, which is always "now"; freshness must be judged on
        the data, so that a LiDAR that stops publishing makes the frame stale even while
        odometry keeps coming (FreshData with ``stamp_field: stamp``).
        """
        if self.points_t is None:
            return self.robot.t
        return min(self.robot.t, self.points_t)


@runtime_checkable
class RobotIO(Protocol):
    """What a backend offers to the tree: sensors in, velocity out."""

    def read(self) -> SensorFrame:
        """Return the newest sensor frame; never blocks."""
        ...

    def command(self, cmd: VelocityCommand) -> None:
        """Send a body-frame velocity command; returns at once."""
        ...


def sensor_pose_in_odom(robot: RobotState | Pose2D, extrinsic: SensorExtrinsic) -> Pose2D:
    """Planar pose of the sensor in odom, from the robot pose and the mount extrinsic."""
    import math

    c, s = math.cos(robot.yaw), math.sin(robot.yaw)
    return Pose2D(
        robot.x + c * extrinsic.x - s * extrinsic.y,
        robot.y + s * extrinsic.x + c * extrinsic.y,
        robot.yaw + extrinsic.yaw,
    )
