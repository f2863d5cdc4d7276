"""MPPI-CBF in closed loop: reaches goals, keeps the CBF condition, respects walls, is reproducible."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from bt_companion.control.cbf import predict_people
from bt_companion.control.closed_loop import Walker, run_loop
from bt_companion.control.costmap import LocalCostmap
from bt_companion.control.motion import rollout_one
from bt_companion.control.mppi import MPPICBF, MPPIConfig, resolve_device
from bt_companion.model import Goal, RobotState, Track

CFG = MPPIConfig(samples=600)


@pytest.fixture(autouse=True, scope="module")
def _threads():
    old = torch.get_num_threads()
    torch.set_num_threads(1)  # the tests share two cores with everything else
    yield
    torch.set_num_threads(old)


def test_reaches_a_static_goal_and_settles():
    log = run_loop(MPPICBF(CFG), (0.0, 0.0, 0.0), Goal(4.0, 2.0, 0.0), 70)
    x, y, yaw = log.poses[-1]
    assert math.hypot(x - 4.0, y - 2.0) < 0.15
    assert abs(yaw) < 0.3
    last = log.results[-1].command
    assert math.hypot(last.vx, last.vy) < 0.2


def test_same_seed_same_commands_other_seed_other_commands():
    def commands(seed: int) -> np.ndarray:
        log = run_loop(MPPICBF(replace(CFG, seed=seed)), (0.0, 0.0, 0.0), Goal(3.0, -1.0, 0.5), 12,
                       walkers=(Walker(1, (2.0, -3.0), (0.0, 1.0)),))
        return np.array([[r.command.vx, r.command.vy, r.command.wz] for r in log.results])

    a, b, c = commands(3), commands(3), commands(4)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


# a smaller controller for the property test: 200 closed loops must run in seconds
PROP_CFG = MPPIConfig(samples=256, horizon=20)


@pytest.mark.slow
@settings(max_examples=200)  # the CI profile (tests/conftest.py): derandomised, no deadline
@given(
    cross_x=st.floats(1.0, 4.5),
    speed=st.floats(0.4, 1.4),
    angle=st.floats(-0.6, 0.6),
    side=st.sampled_from([-1.0, 1.0]),
    seed=st.integers(0, 1000),
)
def test_cbf_condition_never_fails_against_a_crossing_person(cross_x, speed, angle, side, seed):
    # the person walks across the robot's straight path to the goal, reaching it near x = cross_x
    vel = (speed * math.sin(angle), -side * speed * math.cos(angle))
    start = (cross_x - 3.0 * vel[0] / speed, side * 3.0)
    log = run_loop(MPPICBF(replace(PROP_CFG, seed=seed)), (0.0, 0.0, 0.0), Goal(6.0, 0.0, 0.0), 40,
                   walkers=(Walker(1, start, vel),))
    margins = np.array(log.margins)
    assert all(r.safe for r in log.results)
    assert margins.min() >= -1e-5, f"CBF condition failed by {-margins.min():.2e}"
    person = np.array([np.asarray(start) + i * CFG.dt * np.asarray(vel) for i in range(len(log.poses))])
    assert np.linalg.norm(log.positions - person, axis=1).min() >= CFG.person_radius - 1e-6


def test_fast_walker_straight_across_the_path_is_kept_out_of_reach():
    # Found by the property test above: a person at 1.375 m/s crossing at x = 2 m. With the
    # acceleration limits, the discrete CBF condition cannot hold at every step here; the
    # shield must then take the least-violating command (here: get out of the way), which
    # keeps the person beyond the radius, where braking let them walk into the robot (0.42 m).
    vel, start = (0.0, 1.375), (2.0, -3.0)
    log = run_loop(MPPICBF(replace(CFG, seed=1)), (0.0, 0.0, 0.0), Goal(6.0, 0.0, 0.0), 45,
                   walkers=(Walker(1, start, vel),))
    person = np.array([np.asarray(start) + i * CFG.dt * np.asarray(vel) for i in range(len(log.poses))])
    assert np.linalg.norm(log.positions - person, axis=1).min() >= CFG.person_radius
    assert np.array(log.margins).min() > -0.05
    assert sum(not r.safe for r in log.results) <= 2


def test_a_costmap_wall_is_never_crossed():
    wall = np.array([[2.0, y] for y in np.arange(-4.0, 4.01, 0.05)])  # goal behind a long wall
    cm = LocalCostmap.from_points(wall, (0.0, 0.0))
    log = run_loop(MPPICBF(CFG), (0.0, 0.0, 0.0), Goal(4.0, 0.0, 0.0), 60, costmap=cm)
    pos = log.positions
    assert pos[:, 0].max() < 2.0 - 0.4  # never past the inflated face of the wall
    assert not cm.blocked(pos, CFG.tau).any()


def test_a_short_wall_is_walked_around_not_through():
    wall = np.array([[2.0, y] for y in np.arange(-1.0, 1.01, 0.05)])
    cm = LocalCostmap.from_points(wall, (0.0, 0.0))
    log = run_loop(MPPICBF(CFG), (0.0, 0.0, 0.0), Goal(4.0, 0.0, 0.0), 100, costmap=cm)
    pos = log.positions
    assert not cm.blocked(pos, CFG.tau).any()
    crossing = np.flatnonzero((pos[:-1, 0] < 2.0) & (pos[1:, 0] >= 2.0))
    assert len(crossing) == 1 and abs(pos[crossing[0], 1]) > 1.0 + 0.4  # passed beside the wall's end
    assert math.hypot(pos[-1, 0] - 4.0, pos[-1, 1]) < 0.3


def test_goal_problems_are_named():
    ctl = MPPICBF(CFG)
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0)
    cm = LocalCostmap.from_points(np.array([[2.0, 0.0]]), (0.0, 0.0))
    assert "inside an obstacle" in ctl.goal_problem(robot, Goal(2.0, 0.1), cm, 12.0)
    assert "out of reach" in ctl.goal_problem(robot, Goal(40.0, 0.0), cm, 12.0)
    assert "not finite" in ctl.goal_problem(robot, Goal(float("nan"), 0.0), cm, 12.0)
    assert ctl.goal_problem(robot, Goal(1.0, 1.0), cm, 12.0) is None


def test_non_finite_input_is_a_clear_error():
    ctl = MPPICBF(CFG)
    with pytest.raises(ValueError, match="non-finite"):
        ctl.command(RobotState(t=0.0, x=float("nan"), y=0.0, yaw=0.0), Goal(1.0, 0.0))
    with pytest.raises(ValueError, match="non-finite"):
        ctl.command(RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0), Goal(1.0, 0.0),
                    (Track(id=1, t=0.0, x=1.0, y=float("inf")),))


def test_trajectory_starts_at_the_robot_and_follows_the_command():
    ctl = MPPICBF(CFG)
    robot = RobotState(t=0.0, x=1.0, y=2.0, yaw=0.3, vx=0.5)
    res = ctl.command(robot, Goal(3.0, 2.0, 0.0))
    assert res.trajectory.shape == (CFG.horizon + 1, 3)
    np.testing.assert_allclose(res.trajectory[0], [1.0, 2.0, 0.3])
    if not res.shield_active:
        c, s = math.cos(0.3), math.sin(0.3)
        step = res.trajectory[1, :2] - res.trajectory[0, :2]
        cmd = res.command
        np.testing.assert_allclose(step, [0.1 * (c * cmd.vx - s * cmd.vy), 0.1 * (s * cmd.vx + c * cmd.vy)],
                                   atol=1e-5)


def test_warm_start_shifts_with_time():
    ctl = MPPICBF(CFG)
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0)
    ctl.command(robot, Goal(3.0, 0.0, 0.0))
    before = ctl.U.clone()
    ctl._initial_velocity(replace(robot, t=0.1))
    torch.testing.assert_close(ctl.U[:, :-1], before[:, 1:])
    assert torch.all(ctl.U[:, -1] == 0)


def test_asking_for_absent_cuda_fails_cleanly():
    if torch.cuda.is_available():
        pytest.skip("CUDA is present here")
    with pytest.raises(ValueError, match="CUDA is not available"):
        resolve_device("cuda")
    assert resolve_device("auto").type == "cpu"
    with pytest.raises(ValueError, match="unknown torch device"):
        resolve_device("banana")


def test_the_nominal_check_scores_like_the_batch():
    # sample 0 of the batch is the nominal itself, so the float64 check must agree with it
    wall = np.array([[x, -0.9] for x in np.arange(-1.0, 4.0, 0.05)])
    cm = LocalCostmap.from_points(wall, (0.0, 0.0))
    tracks = (Track(id=1, t=0.0, x=1.6, y=0.3, vx=-0.8, vy=0.0), Track(id=2, t=0.0, x=0.5, y=1.4, vx=0.6))
    ctl = MPPICBF(CFG)
    gen = torch.Generator().manual_seed(5)
    ctl.U.copy_(torch.randn((3, CFG.horizon), generator=gen))
    u_before = ctl.U.double().numpy().copy()
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.2, vx=0.9, vy=-0.3)
    ctl.command(robot, Goal(3.0, 0.0, 0.0), tracks, cm)
    v0 = np.array([0.9, -0.3, 0.0])
    poses = rollout_one(u_before, v0, (0.0, 0.0, 0.2), CFG.dt, ctl.limits)
    np.testing.assert_allclose(poses[:, 0], ctl._buf.x[0].numpy(), atol=1e-4)
    np.testing.assert_allclose(poses[:, 1], ctl._buf.y[0].numpy(), atol=1e-4)
    ctx = ctl._last_ctx
    np.testing.assert_allclose(ctx.pred, predict_people(tracks, 0.0, CFG.dt, CFG.horizon))
    ours = ctl._safety_one(ctx, poses, u_before)
    batch = float(ctl._buf.safety[0])
    assert batch > 0  # the case exercises the safety terms
    assert ours == pytest.approx(batch, rel=1e-3)
    # every term, not only the safety ones: sample 0's total is the sum of the terms' single forms
    assert sum(ctl.score_one(ctx, poses, u_before).values()) == pytest.approx(float(ctl._buf.cost[0]), rel=1e-4)


def test_the_fused_batch_equals_the_buffered_one():
    # the opt-in torch.compile path runs the terms' pure forms (fused.make_batch_fn); here uncompiled
    wall = np.array([[x, -0.9] for x in np.arange(-1.0, 4.0, 0.05)])
    cm = LocalCostmap.from_points(wall, (0.0, 0.0))
    tracks = (Track(id=1, t=0.0, x=1.6, y=0.3, vx=-0.8, vy=0.0),)
    eager, fused = MPPICBF(CFG), MPPICBF(CFG)
    fused._fused = fused._batch_fn
    for i in range(4):
        robot = RobotState(t=0.1 * i, x=0.1 * i, y=0.0, yaw=0.2, vx=0.9)
        for goal, people, costmap in ((Goal(3.0, 0.5, 0.3), tracks, cm), (Goal(2.0, -0.5), (), None)):
            ra, rb = eager.command(robot, goal, people, costmap), fused.command(robot, goal, people, costmap)
            (_, ca, sa), (_, cb, sb) = eager._last, fused._last
            torch.testing.assert_close(cb, ca, rtol=1e-4, atol=1e-2)
            torch.testing.assert_close(sb, sa, rtol=1e-4, atol=1e-2)
            np.testing.assert_allclose([rb.command.vx, rb.command.vy, rb.command.wz],
                                       [ra.command.vx, ra.command.vy, ra.command.wz], atol=1e-4)
            assert fused._cost_offset() == pytest.approx(eager._cost_offset(), rel=1e-5, abs=1e-3)
            fused.U.copy_(eager.U)


def test_ticks_faster_than_dt_still_move_the_plan_on():
    ctl = MPPICBF(CFG)
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0)
    ctl.command(robot, Goal(3.0, 0.0, 0.0))
    shifts = 0
    for i in range(1, 9):  # 20 Hz ticks for 0.4 s: the plan must move on by 4 steps
        before = ctl.U.clone()
        ctl._initial_velocity(replace(robot, t=0.05 * i))
        ctl._t_prev = 0.05 * i
        shifts += int(not torch.equal(before, ctl.U))
    assert shifts == 4


def test_threads_apply_during_the_call_only():
    seen = []
    ctl = MPPICBF(replace(CFG, threads=1))
    original = ctl._command

    def spy(*args):
        seen.append(torch.get_num_threads())
        return original(*args)

    ctl._command = spy
    torch.set_num_threads(2)
    try:
        ctl.command(RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0), Goal(1.0, 0.0))
        assert seen == [1]
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(1)


def test_the_next_plan_starts_from_what_the_base_was_sent():
    from bt_companion.control.mppi import MPPICBF, MPPIConfig
    from bt_companion.model import Goal, RobotState, VelocityCommand

    c = MPPICBF(MPPIConfig(samples=64, horizon=10))
    c.command(RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0), Goal(5.0, 0.0, 0.0))
    assert c.previous_command is not None and c.previous_command[0] > 0.0
    c.sent(VelocityCommand.zero())  # a gate braked: the base was told zero
    assert c.previous_command is not None and not c.previous_command.any()
