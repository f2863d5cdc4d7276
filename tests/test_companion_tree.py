"""The shipped companion tree, ticked in the sim: it stays with the right people and touches no one.

Also its stop fallbacks: a LiDAR that stops publishing (odometry still arriving) makes the
tree stop, because freshness is judged on the data's stamps, not on when it was read.
"""

from __future__ import annotations

import numpy as np
import pytest
from py_trees.common import Status

from bt_companion.io import SensorFrame
from bt_companion.model import RobotState, VelocityCommand
from bt_companion.sim.runner import run_episode
from bt_companion.tree import Context, ManualClock, Runtime, load_tree


@pytest.mark.slow
def test_companion_stays_with_the_two_who_remain_in_s3():
    result = run_episode("s3_member_leaves", "companion", seed=2, perception="oracle", duration_s=30.0)
    assert result["success"] is True
    assert result["collision"] is False
    assert result["intimate_intrusion_s"] == 0.0
    assert result["min_member_distance_m"] >= 1.0 - 0.05  # the CBF radius, within tracking noise
    assert result["comfortable_distance_m"] < 2.5
    assert result["group_id_accuracy"] > 0.9  # member 3 dropped after leaving, 1 and 2 kept


@pytest.mark.slow
def test_companion_through_the_passage_with_lidar_perception():
    result = run_episode("s2_obstacles", "companion", seed=0, perception="lidar", duration_s=25.0)
    assert result["perception"] == "lidar"
    assert result["success"] is True and result["collision"] is False
    assert result["group_id_accuracy"] > 0.85


class _ScanStopsRobot:
    """Odometry keeps coming; the LiDAR publishes until ``scan_stops_at`` and then never again."""

    def __init__(self, clock: ManualClock, scan_stops_at: float) -> None:
        self.clock = clock
        self.scan_stops_at = scan_stops_at
        self.commands: list[VelocityCommand] = []
        self._points = np.array([[3.0, 0.0, 0.0]], dtype=np.float32)

    def read(self) -> SensorFrame:
        now = self.clock.now()
        scan_t = min(now, self.scan_stops_at)
        return SensorFrame(t=now, robot=RobotState(t=now, x=0.0, y=0.0, yaw=0.0), points=self._points,
                           points_t=scan_t, mode="ros")

    def command(self, cmd: VelocityCommand) -> None:
        self.commands.append(cmd)


def test_a_dead_lidar_makes_the_companion_stop():
    clock = ManualClock(100.0)
    robot = _ScanStopsRobot(clock, scan_stops_at=101.0)
    tree = load_tree("companion")
    runtime = Runtime(tree=tree, context=Context(io=robot, clock=clock), rate_hz=10)
    runtime.setup()
    sensors_fresh = next(n for n in tree.root.iterate() if n.name == "SensorsFresh")
    for _ in range(10):  # 100.0 .. 100.9: scans arrive, the freshness check passes
        runtime.tick_once()
        assert sensors_fresh.status == Status.SUCCESS
        clock.advance(0.1)
    clock.advance(1.0)  # 102.0: the last scan is 1 s old, odometry is current
    runtime.tick_once()
    assert sensors_fresh.status == Status.FAILURE and "stale" in sensors_fresh.feedback_message
    assert robot.commands[-1] == VelocityCommand.zero()
    stop = next(n for n in tree.root.iterate() if type(n).__name__ == "Stop")
    assert stop.status == Status.SUCCESS
    runtime.shutdown()


@pytest.mark.parametrize(("robot_t", "points_t", "stamp"), [(5.0, None, 5.0), (5.0, 4.2, 4.2), (3.0, 4.0, 3.0)])
def test_frame_stamp_is_its_oldest_data(robot_t, points_t, stamp):
    frame = SensorFrame(t=9.0, robot=RobotState(t=robot_t, x=0, y=0, yaw=0), points_t=points_t)
    assert frame.stamp == stamp
