"""The ESFM law (control.social_force) on hand-made scenes, each value worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bt_companion.control.motion import MotionLimits
from bt_companion.control.social_force import (
    SocialForceConfig,
    anisotropy_weight,
    attraction,
    desired_velocity,
    exponential_repulsion,
    group_motion,
    obstacle_repulsion,
    obstacle_sources,
    people_repulsion,
    side_by_side_goal,
    side_sign,
    social_force_step,
    velocity_command,
)
from bt_companion.model import RobotState, Track

CFG = SocialForceConfig()
A, B, D, LAM = CFG.person_a, CFG.person_b, CFG.person_d, CFG.anisotropy
EAST = np.array([1.0, 0.0])
ORIGIN = np.zeros(2)


def _person(pid: int, x: float, y: float, vx: float = 0.0, vy: float = 0.0) -> Track:
    return Track(id=pid, t=0.0, x=x, y=y, vx=vx, vy=vy)


def _line_of_three(x: float = 0.0, vx: float = 1.0) -> list[Track]:
    """Three abreast across +x, 0.8 m apart, walking at vx."""
    return [_person(1, x, 0.8, vx), _person(2, x, 0.0, vx), _person(3, x, -0.8, vx)]


# -- the defaults are the literature's ---------------------------------------------------------

def test_defaults_are_the_cited_values() -> None:
    assert (A, B, D, LAM) == (2.66, 0.79, 0.4, 0.59)  # Ferrer et al. 2013, robot-person
    assert CFG.tau_s == pytest.approx(1 / 2.3, abs=0.01)  # Ferrer k = 2.3
    assert (CFG.obstacle_a, CFG.obstacle_b) == (50.0, 0.2)  # Helbing & Molnar 1995: U0/R, R


# -- anisotropy and repulsion ------------------------------------------------------------------

def test_anisotropy_is_one_ahead_lambda_behind_and_halfway_beside() -> None:
    toward = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]])
    assert anisotropy_weight(EAST, toward, 0.59) == pytest.approx([1.0, 0.59, 0.59 + 0.41 * 0.5])
    assert anisotropy_weight(ORIGIN, toward, 0.59) == pytest.approx([1.0, 1.0, 1.0])  # no direction: isotropic


def test_one_person_ahead_pushes_back_with_the_exponential() -> None:
    f = exponential_repulsion(ORIGIN, np.array([[2.0, 0.0]]), EAST, A, B, D, LAM)
    expected = A * math.exp((D - 2.0) / B)  # 2.66 exp(-1.6 / 0.79) = 0.3510 m/s^2, anisotropy 1 ahead
    assert f == pytest.approx([-expected, 0.0])
    assert expected == pytest.approx(0.3510, abs=1e-4)


def test_a_person_behind_or_beside_pushes_less() -> None:
    behind = exponential_repulsion(ORIGIN, np.array([[-2.0, 0.0]]), EAST, A, B, D, LAM)
    assert behind == pytest.approx([LAM * A * math.exp((D - 2.0) / B), 0.0])
    beside = exponential_repulsion(ORIGIN, np.array([[0.0, 1.0]]), EAST, A, B, D, LAM)
    w = LAM + (1 - LAM) * 0.5
    assert beside == pytest.approx([0.0, -w * A * math.exp((D - 1.0) / B)])


def test_two_people_add_up_and_the_nearer_one_dominates() -> None:
    f = exponential_repulsion(ORIGIN, np.array([[1.0, 0.0], [0.0, -3.0]]), EAST, A, B, D, LAM)
    w_side = LAM + (1 - LAM) * 0.5
    assert f == pytest.approx([-A * math.exp((D - 1.0) / B), w_side * A * math.exp((D - 3.0) / B)])


def test_people_repulsion_skips_bad_tracks_far_people_and_nobody() -> None:
    good = _person(1, 2.0, 0.0)
    nan = _person(2, float("nan"), 0.0)
    far = _person(3, 50.0, 0.0)
    f = people_repulsion(ORIGIN, [good, nan, far], EAST, CFG)
    assert f == pytest.approx([-A * math.exp((D - 2.0) / B), 0.0])
    assert people_repulsion(ORIGIN, [], EAST, CFG) == pytest.approx([0.0, 0.0])
    assert people_repulsion(ORIGIN, [nan], EAST, CFG) == pytest.approx([0.0, 0.0])
    on_top = exponential_repulsion(ORIGIN, np.array([[0.0, 0.0]]), EAST, A, B, D, LAM)
    assert np.isfinite(on_top).all() and on_top == pytest.approx([0.0, 0.0])


# -- obstacles ---------------------------------------------------------------------------------

def test_a_wall_of_points_pushes_once_from_its_nearest_point() -> None:
    wall = np.column_stack([np.arange(-1.0, 1.0001, 0.05), np.full(41, -1.0)])
    post = np.array([[2.0, 2.0]])
    sources = obstacle_sources(ORIGIN, np.vstack([wall, post]), range_m=3.0, cluster_m=0.3)
    assert sorted(map(tuple, np.round(sources, 6))) == [(0.0, -1.0), (2.0, 2.0)]
    f = obstacle_repulsion(ORIGIN, np.vstack([wall, post]), EAST, CFG)
    w_wall = LAM + (1 - LAM) * 0.5  # straight to the side of the motion
    r_post = math.hypot(2.0, 2.0)
    w_post = LAM + (1 - LAM) * 0.5 * (1 + 2.0 / r_post)  # 45 degrees ahead
    wall_f = np.array([0.0, w_wall * 50.0 * math.exp(-1.0 / 0.2)])
    post_f = -w_post * 50.0 * math.exp(-r_post / 0.2) * np.array([2.0, 2.0]) / r_post
    assert f == pytest.approx(wall_f + post_f)


def test_more_returns_from_the_same_wall_do_not_push_harder() -> None:
    coarse = np.column_stack([np.arange(-1.0, 1.0001, 0.2), np.full(11, -0.8)])
    fine = np.column_stack([np.arange(-1.0, 1.0001, 0.02), np.full(101, -0.8)])
    assert obstacle_repulsion(ORIGIN, coarse, EAST, CFG) == pytest.approx(obstacle_repulsion(ORIGIN, fine, EAST, CFG))


def test_obstacles_out_of_range_nan_or_malformed_give_no_force() -> None:
    assert obstacle_repulsion(ORIGIN, np.array([[10.0, 0.0]]), EAST, CFG) == pytest.approx([0.0, 0.0])
    assert obstacle_repulsion(ORIGIN, np.array([[np.nan, 0.5]]), EAST, CFG) == pytest.approx([0.0, 0.0])
    assert obstacle_repulsion(ORIGIN, np.zeros((0, 2)), EAST, CFG) == pytest.approx([0.0, 0.0])
    assert obstacle_repulsion(ORIGIN, np.zeros(3), EAST, CFG) == pytest.approx([0.0, 0.0])


# -- the side-by-side goal and the attraction -------------------------------------------------

def test_goal_is_beside_the_outermost_member_on_the_robots_side() -> None:
    g = group_motion(_line_of_three())
    assert g is not None
    assert g.centroid == pytest.approx([0.0, 0.0]) and g.heading == pytest.approx([1.0, 0.0])
    assert g.half_width == pytest.approx(0.8)
    right = side_sign(np.array([-1.0, -2.0]), g, "auto")
    assert right == -1.0
    assert side_by_side_goal(g, right, CFG) == pytest.approx([0.0, -1.8])  # 0.8 + rho 1.0
    assert side_by_side_goal(g, side_sign(ORIGIN, g, "left"), CFG) == pytest.approx([0.0, 1.8])


def test_goal_follows_the_centroid_of_the_members_given() -> None:
    """The ESFM's weakness on purpose: a member walking away drags the centroid and the goal."""
    members = [_person(1, 10.0, 0.8, 1.0), _person(2, 10.0, 0.0, 1.0), _person(3, 12.0, -5.0, 0.7, -0.7)]
    g = group_motion(members)
    assert g is not None
    assert g.centroid == pytest.approx([32.0 / 3, -4.2 / 3])
    goal = side_by_side_goal(g, -1.0, CFG)
    assert goal[1] < -4.0  # pulled out beside the leaver, 4 m from the two who stay


def test_a_standing_group_keeps_the_heading_it_was_given() -> None:
    standing = [_person(1, 0.0, 0.0), _person(2, 0.0, 1.0)]
    g = group_motion(standing, fallback_heading=np.array([0.0, 2.0]))
    assert g is not None and g.heading == pytest.approx([0.0, 1.0])
    assert group_motion(standing).heading == pytest.approx([1.0, 0.0])  # type: ignore[union-attr]
    assert group_motion([]) is None
    assert group_motion([_person(1, float("nan"), 0.0)]) is None


def test_attraction_is_the_relaxation_to_the_desired_velocity() -> None:
    assert attraction(np.array([1.0, 0.0]), np.array([0.2, 0.4]), 0.5) == pytest.approx([1.6, -0.8])


def test_desired_velocity_is_the_group_velocity_plus_the_approach_capped() -> None:
    v = desired_velocity(np.array([0.0, -2.3]), np.array([0.0, -1.8]), np.array([1.0, 0.0]), CFG)
    assert v == pytest.approx([1.0, 0.5])  # (goal - p) / 1 s
    far = desired_velocity(np.array([-20.0, 0.0]), np.array([0.0, 0.0]), np.array([1.0, 0.0]), CFG)
    assert np.linalg.norm(far) == pytest.approx(CFG.max_speed_mps)
    assert far[1] == pytest.approx(0.0)


# -- force -> command ----------------------------------------------------------------------------

LIMITS = MotionLimits()


def test_force_integrates_into_a_body_frame_command() -> None:
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=math.pi / 2, vx=1.0)  # moving +y in odom
    cmd = velocity_command(robot, np.array([1.0, 0.0]), np.array([0.0, 1.0]), 0.1, CFG, LIMITS)
    # odom v+ = (0, 1) + 0.1 (1, 0) = (0.1, 1); odom +x is body -y when facing +y
    assert (cmd.vx, cmd.vy, cmd.wz) == pytest.approx((1.0, -0.1, 0.0), abs=1e-9)


def test_command_is_clipped_to_the_limits() -> None:
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0, vx=1.5)
    cmd = velocity_command(robot, np.array([500.0, 500.0]), np.array([-1.0, 0.0]), 0.1, CFG, LIMITS)
    speed_cap = CFG.max_speed_mps
    assert math.hypot(cmd.vx, cmd.vy) <= speed_cap + 1e-9
    assert abs(cmd.vy) <= LIMITS.ay_max * 0.1 + 1e-9  # one step of acceleration from rest sideways
    assert abs(cmd.wz) <= min(LIMITS.wz_max, LIMITS.aw_max * 0.1) + 1e-9
    tight = MotionLimits(vx_max=0.5, vy_max=0.2, wz_max=0.3, ax_max=100.0, ay_max=100.0, aw_max=100.0)
    cmd = velocity_command(robot, np.array([500.0, 500.0]), np.array([-1.0, 0.0]), 0.1, CFG, tight)
    assert cmd.vx == pytest.approx(0.5) and cmd.vy == pytest.approx(0.2) and cmd.wz == pytest.approx(0.3)
    back = velocity_command(RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0), np.array([-500.0, 0.0]), EAST, 0.1, CFG,
                            MotionLimits(ax_max=100.0))
    assert back.vx == pytest.approx(LIMITS.vx_min)


def test_yaw_turns_to_the_group_heading_the_short_way() -> None:
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=-math.pi + 0.1)
    cmd = velocity_command(robot, ORIGIN, np.array([-1.0, 0.0]), 0.1, SocialForceConfig(yaw_gain=1.0), LIMITS)
    assert cmd.wz == pytest.approx(-0.1, abs=1e-9)


def test_nan_force_or_state_gives_zero() -> None:
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0)
    assert velocity_command(robot, np.array([np.nan, 0.0]), EAST, 0.1, CFG, LIMITS).is_zero()
    g = group_motion(_line_of_three(x=2.0))
    assert g is not None
    bad = RobotState(t=0.0, x=float("nan"), y=0.0, yaw=0.0)
    result = social_force_step(bad, g, _line_of_three(x=2.0), np.zeros((0, 2)), -1.0, 0.1, CFG, LIMITS)
    assert result.command.is_zero()
    assert result.total == pytest.approx([0.0, 0.0])


def test_one_step_sums_the_three_forces() -> None:
    """A robot at its side-by-side point, walking with the group: only the repulsions act."""
    members = _line_of_three(x=0.0, vx=1.0)
    g = group_motion(members)
    assert g is not None
    robot = RobotState(t=0.0, x=0.0, y=-1.8, yaw=0.0, vx=1.0)
    post = np.array([[0.0, -3.0]])
    r = social_force_step(robot, g, members, post, -1.0, 0.1, CFG, LIMITS)
    assert r.goal == pytest.approx([0.0, -1.8])
    assert r.goal_force == pytest.approx([0.0, 0.0])
    w_side = LAM + (1 - LAM) * 0.5
    expected_people = sum(w_side * A * math.exp((D - dy) / B) for dy in (1.0, 1.8, 2.6))
    assert r.people_force == pytest.approx([0.0, -expected_people])  # pushed out, away from the group
    assert r.obstacle_force == pytest.approx([0.0, w_side * 50.0 * math.exp(-1.2 / 0.2)])  # pushed in
    assert r.command.vy == pytest.approx(0.1 * r.total[1])  # v+ = v + F dt, body = odom at yaw 0
    assert r.command.vx == pytest.approx(1.0)


def test_from_far_behind_it_closes_in_and_then_walks_alongside() -> None:
    """Integrating the law on a perfect base: the robot reaches the group's side and stays there."""
    x, y, vx, vy = -4.0, -3.0, 0.0, 0.0
    dt = 0.1
    for k in range(200):
        members = _line_of_three(x=k * dt * 1.0, vx=1.0)
        g = group_motion(members)
        assert g is not None
        robot = RobotState(t=k * dt, x=x, y=y, yaw=0.0, vx=vx, vy=vy)
        cmd = social_force_step(robot, g, members, np.zeros((0, 2)), -1.0, dt, CFG, LIMITS).command
        vx, vy = cmd.vx, cmd.vy
        x, y = x + vx * dt, y + vy * dt
    group_x = 200 * dt - dt
    assert abs(x - group_x) < 0.3  # level with the group
    assert -3.0 < y < -1.8  # beside the outermost member (-0.8), pushed a little beyond rho by its repulsion
    assert vx == pytest.approx(1.0, abs=0.05)


# -- configuration -----------------------------------------------------------------------------

@pytest.mark.parametrize(("kwargs", "why"), [
    ({"anisotropy": 1.5}, r"SocialForceConfig\.anisotropy must be <= 1"),
    ({"person_b": 0.0}, r"SocialForceConfig\.person_b must be > 0"),
    ({"side": "behind"}, r"SocialForceConfig\.side must be one of"),
    ({"tau_s": float("nan")}, r"SocialForceConfig\.tau_s must be finite"),
])
def test_bad_settings_are_errors(kwargs: dict[str, object], why: str) -> None:
    with pytest.raises(ValueError, match=why):
        SocialForceConfig(**kwargs)  # type: ignore[arg-type]
