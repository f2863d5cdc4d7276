"""The follow law behind FollowNearest: the point beside a person and the command toward it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bt_companion.control.follow import FollowConfig, beside_point, follow_command
from bt_companion.model import RobotState, Track


def _walker(vx: float = 1.2, vy: float = 0.0, x: float = 5.0, y: float = 0.0) -> Track:
    return Track(id=1, t=0.0, x=x, y=y, vx=vx, vy=vy)


def test_beside_a_walker_on_the_robots_side_and_on_a_forced_side() -> None:
    person = _walker()
    assert np.allclose(beside_point(person, np.array([4.0, -2.0]), 1.0, "auto"), [5.0, -1.0])
    assert np.allclose(beside_point(person, np.array([4.0, 2.0]), 1.0, "auto"), [5.0, 1.0])
    assert np.allclose(beside_point(person, np.array([4.0, -2.0]), 1.5, "left"), [5.0, 1.5])


def test_beside_a_standing_person_is_toward_the_robot() -> None:
    person = _walker(vx=0.1)
    assert np.allclose(beside_point(person, np.array([5.0, 3.0]), 1.0, "auto"), [5.0, 1.0])


def test_command_is_feedforward_plus_pull_clipped_and_in_the_body_frame() -> None:
    person = _walker()
    cfg = FollowConfig(gain=1.0, feedforward=1.0, max_speed_mps=5.0)
    at_target = RobotState(t=0.0, x=5.0, y=-1.0, yaw=0.0)
    cmd = follow_command(at_target, person, cfg)
    assert (cmd.vx, cmd.vy) == pytest.approx((1.2, 0.0))  # feed-forward only
    turned = RobotState(t=0.0, x=5.0, y=-1.0, yaw=math.pi / 2)
    cmd = follow_command(turned, person, cfg)
    assert (cmd.vx, cmd.vy) == pytest.approx((0.0, -1.2), abs=1e-9)  # odom +x is body -y
    far = RobotState(t=0.0, x=-20.0, y=-1.0, yaw=0.0)
    cmd = follow_command(far, person, FollowConfig(max_speed_mps=1.5))
    assert math.hypot(cmd.vx, cmd.vy) == pytest.approx(1.5)


def test_heading_error_wraps_across_pi() -> None:
    person = _walker(vx=-1.2)  # walks along yaw = pi
    robot = RobotState(t=0.0, x=5.0, y=1.0, yaw=-math.pi + 0.1)
    cmd = follow_command(robot, person, FollowConfig(yaw_gain=1.0))
    assert cmd.wz == pytest.approx(-0.1, abs=1e-9)  # turn 0.1 rad clockwise, not 2 pi - 0.1 the other way


def test_config_ranges_are_declared_once() -> None:
    with pytest.raises(ValueError, match=r"FollowConfig\.side must be one of"):
        FollowConfig(side="behind")
    with pytest.raises(ValueError, match=r"FollowConfig\.offset_m must be >= 0\.3"):
        FollowConfig(offset_m=0.1)
