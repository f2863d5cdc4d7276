"""People as Planner (the pp baseline): the leader score by hand, the bonus, the sub-goal, the source's controller."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bt_companion.control.people_as_planner import (
    DISQUALIFIED,
    PeopleAsPlanner,
    PeopleAsPlannerConfig,
    StartingHeading,
    goal_score,
    greedy_groups,
    leader_scores,
    occluded,
    position_score,
    social_force_command,
    social_force_velocity,
    subgoal_behind,
    velocity_score,
)
from bt_companion.model import RobotState, Track

CFG = PeopleAsPlannerConfig()
GOAL = np.array([100.0, 0.0])
ORIGIN = np.zeros(2)


def _rows(x: float, y: float, vx: float, vy: float, n: int = 10) -> list[tuple[float, float, float, float]]:
    return [(x, y, vx, vy)] * n


def test_goal_score_is_the_heading_cosine_within_60_degrees() -> None:
    assert goal_score(_rows(0, 0, 1.1, 0), GOAL, CFG) == pytest.approx(1.0)
    a = math.radians(50)
    assert goal_score(_rows(0, 0, math.cos(a), math.sin(a)), GOAL, CFG) == pytest.approx(math.cos(a))
    a = math.radians(70)
    assert goal_score(_rows(0, 0, math.cos(a), math.sin(a)), GOAL, CFG) == DISQUALIFIED
    assert goal_score(_rows(0, 0, 0, 0), GOAL, CFG) == DISQUALIFIED
    # the mean over the last 10 rows: older rows walking away do not count
    traj = _rows(0, 0, -1.0, 0, n=15) + _rows(0, 0, 1.0, 0)
    assert goal_score(traj, GOAL, CFG) == pytest.approx(1.0)


def test_velocity_score_against_the_ideal_1_4() -> None:
    assert velocity_score(_rows(0, 0, 1.1, 0), CFG) == pytest.approx(1 - 0.3 / 1.4)
    assert velocity_score(_rows(0, 0, 2.0, 0), CFG) == pytest.approx(1 - 0.6 / 1.4)
    assert velocity_score(_rows(0, 0, 3.0, 0), CFG) == 0.0
    assert velocity_score(_rows(0, 0, 0.4, 0), CFG) == pytest.approx((0.4 - 1.4) / 1.4)
    assert velocity_score(_rows(0, 0, 0.05, 0), CFG) == DISQUALIFIED


def test_position_score_ahead_and_behind() -> None:
    d = math.sqrt(10.0)
    assert position_score(np.array([3.0, 1.0]), ORIGIN, GOAL, CFG) == pytest.approx((3 / d + 1 - d / 10) / 2)
    assert position_score(np.array([0.0, 3.0]), ORIGIN, GOAL, CFG) == -1.75  # level with the robot
    assert position_score(np.array([-2.0, 0.0]), ORIGIN, GOAL, CFG) == -1.75  # behind
    assert position_score(np.array([20.0, 0.0]), ORIGIN, GOAL, CFG) == pytest.approx(0.5)  # far: cosine only


def test_the_leader_score_by_hand_and_the_current_leaders_bonus() -> None:
    # A: straight ahead 4 m, 1.4 m/s toward the goal. B: 3 m ahead and 1 m left, 1.1 m/s.
    trajectories = {1: _rows(4.0, 0.0, 1.4, 0.0), 2: _rows(3.0, 1.0, 1.1, 0.0)}
    d_b = math.sqrt(10.0)
    goal_b = (100 - 3) / math.hypot(97, -1)  # heading +x against the direction to the goal from B
    by_hand = {
        1: 1.0 * 1.0 + 0.5 * 1.0 + 1.0 * (1.0 + (1 - 0.4)) / 2,
        2: 1.0 * goal_b + 0.5 * (1 - 0.3 / 1.4) + 1.0 * (3 / d_b + 1 - d_b / 10) / 2,
    }
    scores = leader_scores(trajectories, ORIGIN, GOAL, None, CFG)
    assert {k: s.total for k, s in scores.items()} == pytest.approx(by_hand)
    with_bonus = leader_scores(trajectories, ORIGIN, GOAL, 2, CFG)
    assert with_bonus[2].total == pytest.approx(by_hand[2] + 0.05)
    assert with_bonus[1].total == pytest.approx(by_hand[1])
    assert leader_scores(trajectories, ORIGIN, GOAL, None, CFG, exclude=frozenset({1})).keys() == {2}


def test_the_bonus_keeps_a_leader_that_is_barely_beaten() -> None:
    planner = PeopleAsPlanner(PeopleAsPlannerConfig(group_distance_m=0.0))  # no group switching here
    planner.goal = GOAL.copy()
    # two walkers 6 m apart across the goal line, equally good; 2 a hair farther from the robot
    a = Track(id=1, t=0.0, x=5.0, y=-3.0, vx=1.4)
    b = Track(id=2, t=0.0, x=5.0, y=3.02, vx=1.4)
    planner.observe(ORIGIN, (a, b))
    first = planner.plan(ORIGIN, (a, b))
    assert first.leader_id == 1 and first.mode == "leader"
    gap = first.scores[1].total - first.scores[2].total
    assert 0.0 < gap < 0.05
    # now 1 falls a little behind 2 (less than the bonus): 1 stays the leader
    a2 = Track(id=1, t=0.1, x=5.0, y=-3.04, vx=1.4)
    b2 = Track(id=2, t=0.1, x=5.0, y=3.0, vx=1.4)
    planner.observe(ORIGIN, (a2, b2))
    second = planner.plan(ORIGIN, (a2, b2))
    assert second.scores[2].total - (second.scores[1].total - 0.05) > 0.0  # 2 wins without the bonus
    assert second.leader_id == 1


def test_a_leader_in_a_group_hands_over_to_the_member_nearest_the_robot() -> None:
    planner = PeopleAsPlanner()
    planner.goal = GOAL.copy()
    far = Track(id=1, t=0.0, x=8.0, y=0.0, vx=1.4)  # straight ahead: the best score
    near = Track(id=2, t=0.0, x=6.5, y=1.2, vx=1.0)  # 1.9 m from 1, 0.4 m/s slower: its group, scoring less
    planner.observe(ORIGIN, (far, near))
    step = planner.plan(ORIGIN, (far, near))
    assert step.scores[1].total > step.scores[2].total > 0.0
    assert step.leader_id == 2


def test_the_greedy_grouping_is_not_transitive() -> None:
    row = tuple(Track(id=i, t=0.0, x=1.5 * i, y=0.0, vx=1.0) for i in range(3))
    assert [[tr.id for tr in g] for g in greedy_groups(row, CFG)] == [[0, 1]]
    fast = Track(id=9, t=0.0, x=0.5, y=0.0, vx=2.0)
    assert [[tr.id for tr in g] for g in greedy_groups((row[0], fast), CFG)] == []


def test_people_and_obstacles_hide_who_is_behind_them() -> None:
    front = Track(id=1, t=0.0, x=2.0, y=0.0)
    behind = Track(id=2, t=0.0, x=4.0, y=0.3)
    aside = Track(id=3, t=0.0, x=2.0, y=3.0)
    assert occluded(ORIGIN, (front, behind, aside), None, CFG) == {2}
    wall = np.array([[0.7, 1.05 + 0.05 * k] for k in range(-5, 6)])  # across the line to 3, far from both
    assert occluded(ORIGIN, (front, aside), wall, CFG) == {3}


def test_the_sub_goal_is_straight_back_when_clear_and_pushed_out_when_crowded() -> None:
    leader = np.array([5.0, 0.0])
    assert np.allclose(subgoal_behind(leader, ORIGIN, np.zeros((0, 2)), CFG), [4.2, 0.0])
    # someone 1.5 m to the leader's left: the clearest candidate is 0.8 m to its right (2.3 m away)
    assert np.allclose(subgoal_behind(leader, ORIGIN, np.array([[5.0, 1.5]]), CFG), [5.0, -0.8], atol=1e-9)
    # 1.0 m to its left: the best is only 1.8 m clear, so it is pushed out by 2 / 1.8
    assert np.allclose(subgoal_behind(leader, ORIGIN, np.array([[5.0, 1.0]]), CFG), [5.0, -0.8 * 2 / 1.8],
                       atol=1e-9)


def test_with_nobody_to_follow_the_robot_heads_for_its_goal_or_stays() -> None:
    standing = (Track(id=1, t=0.0, x=3.0, y=0.0),)
    planner = PeopleAsPlanner()
    planner.goal = GOAL.copy()
    planner.observe(ORIGIN, standing)
    step = planner.plan(ORIGIN, standing)
    assert step.leader_id is None and step.mode == "goal" and step.scores[1].velocity == DISQUALIFIED
    assert np.allclose(step.subgoal, [3.0, 0.0]) and step.speed == pytest.approx(1.4)
    stay = PeopleAsPlanner(PeopleAsPlannerConfig(no_leader="stay"))
    stay.goal = GOAL.copy()
    stay.observe(ORIGIN, standing)
    step = stay.plan(np.array([1.0, 2.0]), standing)
    assert step.mode == "stay" and np.allclose(step.subgoal, [1.0, 2.0]) and step.speed == 0.0


def test_speed_is_the_leaders_when_near_and_the_catch_up_speed_when_far() -> None:
    planner = PeopleAsPlanner()
    planner.goal = GOAL.copy()
    near = (Track(id=1, t=0.0, x=1.2, y=0.0, vx=1.1),)
    planner.observe(ORIGIN, near)
    assert planner.plan(ORIGIN, near).speed == pytest.approx(1.1)
    far = (Track(id=1, t=0.1, x=3.0, y=0.0, vx=1.1),)
    planner.observe(ORIGIN, far)
    assert planner.plan(ORIGIN, far).speed == pytest.approx(2.0)


def test_the_starting_heading_is_the_way_the_members_first_walked() -> None:
    heading = StartingHeading(CFG)
    def at(dx: float, dy: float = 0.0) -> tuple[Track, ...]:
        return (Track(id=1, t=0.0, x=dx, y=dy, vx=1.0), Track(id=2, t=0.0, x=dx, y=1.0 + dy, vx=1.0))
    assert heading.update(at(0.0)) is None
    assert heading.update(at(0.6)) is None  # not 1 m yet
    goal = heading.update(at(1.2, 0.1))
    direction = np.array([1.2, 0.1]) / math.hypot(1.2, 0.1)
    assert goal is not None and np.allclose(goal, np.array([1.2, 0.6]) + 100.0 * direction)


def test_the_sources_social_force_by_hand() -> None:
    v = social_force_velocity(np.array([3.0, 4.0]), ORIGIN, np.zeros(2), 1.0, np.zeros((0, 2)), None, CFG)
    assert np.allclose(v, [0.6, 0.8])
    # the nearest person 1.5 m behind (robot radius 1.0 + person 0.5): a push of A = 1.5 m/s, then clipped
    v = social_force_velocity(np.array([3.0, 4.0]), ORIGIN, np.zeros(2), 1.0, np.array([[-1.5, 0.0], [-3.0, 0.0]]),
                              None, CFG)
    assert np.allclose(v, np.array([2.1, 0.8]) / math.hypot(2.1, 0.8))
    # only the nearest obstacle point pushes, at 0.3 A exp((1.0 - d) / 1.0)
    v = social_force_velocity(np.array([0.0, 4.0]), ORIGIN, np.zeros(2), 1.0, np.zeros((0, 2)),
                              np.array([[-2.0, 0.0], [-3.0, 0.0]]), CFG)
    raw = np.array([0.3 * 1.5 * math.exp(-1.0), 1.0])
    assert np.allclose(v, raw / np.linalg.norm(raw))
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=math.pi / 2)
    planner = PeopleAsPlanner()
    planner.goal = GOAL.copy()
    leader = (Track(id=1, t=0.0, x=3.0, y=0.0, vx=1.2),)  # 3 m ahead: catch up at 2 m/s, pushed back by it
    planner.observe(ORIGIN, leader)
    step = planner.plan(ORIGIN, leader)
    cmd = social_force_command(robot, step, leader, None, GOAL, CFG)
    assert cmd.vx == pytest.approx(0.0, abs=1e-9)  # odom +x is body -y when facing +y
    assert cmd.vy == pytest.approx(-(2.0 - 1.5 * math.exp(-1.5)))
    assert cmd.wz == pytest.approx(1.5 * -math.pi / 2)  # turning to face its goal
    near = (Track(id=1, t=0.0, x=1.0, y=0.0, vx=1.2),)  # 1 m ahead: the push beats the leader's speed
    planner.observe(ORIGIN, near)
    cmd = social_force_command(RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0), planner.plan(ORIGIN, near), near, None, GOAL,
                               CFG)
    assert (cmd.vx, cmd.vy, cmd.wz) == pytest.approx((-1.2, 0.0, 0.0))  # backs off, still facing the goal


def test_bad_settings_are_errors() -> None:
    with pytest.raises(ValueError, match="score_steps"):
        PeopleAsPlannerConfig(score_steps=30, history_steps=25)
    with pytest.raises(ValueError, match="controller"):
        PeopleAsPlannerConfig(controller="dwa")
    with pytest.raises(RuntimeError, match="goal"):
        PeopleAsPlanner().plan(ORIGIN, ())
