"""The individual follower behind the mppi_follow baseline: whom it follows and where it puts the goal."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bt_companion.control.person_following import (
    PersonFollower,
    PersonFollowingConfig,
    clear_goal,
    nearest_member,
    offset_goal,
)
from bt_companion.model import Track

MEMBERS = frozenset({1, 2, 3})


def _walker(pid: int, x: float, y: float, vx: float = 1.1, vy: float = 0.0, t: float = 0.0) -> Track:
    return Track(id=pid, t=t, x=x, y=y, vx=vx, vy=vy)


def _group_at(t: float, dx: float = 0.0) -> tuple[Track, ...]:
    """Three members walking +x in a row across y, and a stranger walking beside the robot."""
    return (_walker(1, 1.0 + dx, 0.8, t=t), _walker(2, 1.0 + dx, 0.0, t=t), _walker(3, 1.0 + dx, -0.8, t=t),
            _walker(9, 0.5 + dx, -2.6, t=t))


def test_the_target_is_the_member_nearest_the_robot_never_a_stranger() -> None:
    robot = np.array([0.0, -1.8])
    tracks = _group_at(0.0)  # the stranger 9 is nearer the robot (0.94 m) than member 3 (1.41 m)
    assert nearest_member(robot, tracks, MEMBERS).id == 3
    assert nearest_member(robot, tracks, frozenset({7})) is None
    follower = PersonFollower()
    step = follower.step(0.0, robot, tracks, MEMBERS)
    assert (step.status, step.target_id) == ("following", 3)


def test_no_target_before_a_group_is_known() -> None:
    follower = PersonFollower()
    step = follower.step(0.0, np.array([0.0, -1.8]), _group_at(0.0), None)
    assert step.status == "waiting" and step.goal_xy is None and follower.target_id is None
    step = follower.step(0.1, np.array([0.0, -1.8]), _group_at(0.1), frozenset({5}))  # nobody of it in view
    assert step.status == "waiting" and step.goal_xy is None


def test_the_target_is_kept_when_another_member_comes_nearer_and_the_group_is_forgotten() -> None:
    follower = PersonFollower()
    follower.step(0.0, np.array([0.0, -1.8]), _group_at(0.0), MEMBERS)
    # the robot has drifted to the far side: member 1 is now the nearest by far
    step = follower.step(1.0, np.array([2.0, 2.0]), _group_at(1.0, dx=1.1), None)
    assert step.target_id == 3 and step.status == "following"
    step = follower.step(2.0, np.array([3.0, 2.0]), _group_at(2.0, dx=2.2), frozenset({1, 2}))  # a new group
    assert step.target_id == 3  # read only to choose the target


def test_the_goal_is_at_the_fixed_offset_on_the_robots_side_and_stays_there() -> None:
    config = PersonFollowingConfig(offset_back_m=0.5, offset_side_m=1.2)
    follower = PersonFollower(config)
    step = follower.step(0.0, np.array([0.0, -1.8]), _group_at(0.0), MEMBERS)
    assert np.allclose(step.goal_xy, [1.0 - 0.5, -0.8 - 1.2]) and step.yaw == pytest.approx(0.0)
    # the robot crosses to the target's left: the offset does not flip with it
    step = follower.step(0.1, np.array([1.5, 1.0]), _group_at(0.1, dx=0.11), MEMBERS)
    assert np.allclose(step.goal_xy, [1.11 - 0.5, -2.0])


def test_offset_in_the_targets_heading_frame_and_forced_sides() -> None:
    config = PersonFollowingConfig(offset_back_m=1.0, offset_side_m=0.5)
    heading = math.pi / 2  # walking +y: behind is -y, left is -x
    goal, yaw = offset_goal(np.array([2.0, 3.0]), heading, np.zeros(2), +1.0, config)
    assert np.allclose(goal, [1.5, 2.0]) and yaw == pytest.approx(heading)
    goal, _ = offset_goal(np.array([2.0, 3.0]), heading, np.zeros(2), -1.0, config)
    assert np.allclose(goal, [2.5, 2.0])
    follower = PersonFollower(PersonFollowingConfig(side="left"))
    step = follower.step(0.0, np.array([0.0, -1.8]), _group_at(0.0), MEMBERS)  # robot on the right, side forced
    assert np.allclose(step.goal_xy, [1.0, -0.8 + 1.2])


def test_before_the_target_walks_the_goal_is_toward_the_robot() -> None:
    config = PersonFollowingConfig(offset_back_m=0.0, offset_side_m=1.5)
    goal, yaw = offset_goal(np.array([0.0, 0.0]), None, np.array([0.0, -4.0]), 1.0, config)
    assert np.allclose(goal, [0.0, -1.5]) and yaw is None
    follower = PersonFollower(config)
    standing = (Track(id=1, t=0.0, x=0.0, y=0.0),)
    step = follower.step(0.0, np.array([0.0, -4.0]), standing, frozenset({1}))
    assert np.allclose(step.goal_xy, [0.0, -1.5]) and follower.heading is None


def test_a_vanished_id_is_coasted_then_reacquired_by_a_new_track_only() -> None:
    config = PersonFollowingConfig(reacquire_gate_m=1.0, coast_s=2.0)
    follower = PersonFollower(config)
    follower.step(0.0, np.array([0.0, -1.8]), _group_at(0.0), MEMBERS)
    # 3 vanishes; member 2, seen beside it, is the only track near where 3 should be: not taken
    at_half = (_walker(1, 1.55, 0.8, t=0.5), _walker(2, 1.55, -0.6, t=0.5))
    step = follower.step(0.5, np.array([0.5, -1.8]), at_half, None)
    assert step.status == "coasting" and step.target_id == 3
    assert np.allclose(step.goal_xy, [1.0 + 1.1 * 0.5, -0.8 - 1.2])  # predicted at its last velocity
    # a new ID appears 0.3 m from the prediction: that is the target now
    reborn = (_walker(1, 1.88, 0.8, t=0.8), _walker(2, 1.88, 0.0, t=0.8), _walker(17, 1.88, -0.5, t=0.8))
    step = follower.step(0.8, np.array([0.8, -1.8]), reborn, None)
    assert (step.status, step.target_id) == ("reacquired", 17)
    step = follower.step(0.9, np.array([0.9, -1.8]), reborn, None)
    assert (step.status, step.target_id) == ("following", 17)


def test_a_target_unseen_for_longer_than_coast_s_is_given_up_for_good() -> None:
    follower = PersonFollower(PersonFollowingConfig(coast_s=1.0))
    follower.step(0.0, np.array([0.0, -1.8]), _group_at(0.0), MEMBERS)
    others = (_walker(1, 2.0, 0.8, t=1.5),)
    step = follower.step(1.5, np.array([0.0, -1.8]), others, MEMBERS)
    assert step.status == "lost" and step.goal_xy is None
    step = follower.step(1.6, np.array([0.0, -1.8]), _group_at(1.6), MEMBERS)  # back in view: still lost
    assert step.status == "lost" and follower.given_up


def test_a_blocked_offset_point_switches_side_then_goes_behind() -> None:
    config = PersonFollowingConfig(offset_back_m=0.0, offset_side_m=1.2, obstacle_clearance_m=0.7)
    target, robot = np.array([10.0, 0.0]), np.array([9.0, -1.5])
    wall_right = np.array([[10.0, -1.0], [10.5, -1.0], [9.5, -1.0]])
    goal, _ = clear_goal(target, 0.0, robot, -1.0, wall_right, config)
    assert np.allclose(goal, [10.0, 1.2])  # the other side
    passage = np.vstack([wall_right, wall_right * np.array([1.0, -1.0])])  # faces at y = -1 and +1
    goal, _ = clear_goal(target, 0.0, robot, -1.0, passage, config)
    assert np.allclose(goal, [8.8, 0.0])  # straight behind at the same distance
    goal, _ = clear_goal(target, 0.0, robot, -1.0, np.array([[30.0, 0.0]]), config)
    assert np.allclose(goal, [10.0, -1.2])  # clear: the fixed offset
    # everything blocked (a wall 0.5 m behind too): the clearest of the three, here the far side at 0.6 m
    boxed = np.vstack([wall_right, np.array([[10.0, 1.8]]), np.array([[8.8, -0.5], [8.8, 0.5]])])
    goal, _ = clear_goal(target, 0.0, robot, -1.0, boxed, config)
    assert np.allclose(goal, [10.0, 1.2])


def test_an_offset_on_the_target_is_a_configuration_error() -> None:
    with pytest.raises(ValueError, match="offset"):
        PersonFollowingConfig(offset_back_m=0.1, offset_side_m=0.1)
    with pytest.raises(ValueError, match="side"):
        PersonFollowingConfig(side="middle")


def test_the_goal_moves_with_the_target_and_not_while_it_stands() -> None:
    follower = PersonFollower()
    step = follower.step(0.0, np.array([0.0, -1.8]), _group_at(0.0), MEMBERS)
    assert step.velocity == pytest.approx((1.1, 0.0))  # the target's: MPPI tracks where the point will be
    still = tuple(_walker(t.id, t.x, t.y, vx=0.0, t=1.0) for t in _group_at(0.0))
    assert follower.step(1.0, np.array([0.0, -1.8]), still, MEMBERS).velocity == (0.0, 0.0)
