"""The MPPI cost terms one by one: each formula on a tiny hand-computed case, batch == single form.

And a new term, defined and registered here (outside the package), changes the plan.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping

import numpy as np
import pytest
import torch

from bt_companion.control.costmap import LocalCostmap
from bt_companion.control.costs import (
    COST_TERMS,
    CBFCost,
    ControlCost,
    CostContext,
    CostTerm,
    FacingCost,
    GridRef,
    ObstacleCost,
    PeopleForecast,
    Rollout,
    TrackingCost,
    Workspace,
    register_cost_term,
    unregister_cost_term,
)
from bt_companion.control.costs.base import Scalars
from bt_companion.control.mppi import MPPICBF, MPPIConfig
from bt_companion.model import Goal, RobotState

DT = 0.1
CPU = torch.device("cpu")


@pytest.fixture(autouse=True)
def _threads() -> Iterator[None]:
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


def _ctx(poses0: tuple[float, float, float] = (0.0, 0.0, 0.0), goal: tuple[float, float] = (0.0, 0.0),
         goal_yaw: float | None = None, u: np.ndarray | None = None, pred: np.ndarray | None = None,
         costmap: LocalCostmap | None = None, tau: float = 50.0, horizon: int = 2,
         goal_v: tuple[float, float] = (0.0, 0.0)) -> CostContext:
    """A context as the controller builds it, from plain numbers."""
    pred = np.zeros((0, horizon + 1, 2)) if pred is None else pred
    people = None
    if len(pred):
        px = torch.tensor(pred[:, :, 0], dtype=torch.float32)
        py = torch.tensor(pred[:, :, 1], dtype=torch.float32)
        people = PeopleForecast(px[:, 1:], py[:, 1:], (px[:, 0] - poses0[0]) ** 2 + (py[:, 0] - poses0[1]) ** 2)
    grid = None
    if costmap is not None and np.any(costmap.grid >= tau):
        nx, ny = costmap.grid.shape
        grid = GridRef(torch.from_numpy(costmap.padded_indicator(tau)).view(-1), costmap.origin_x,
                       costmap.origin_y, costmap.resolution, nx, ny)
    u_t = torch.zeros((3, horizon)) if u is None else torch.tensor(u, dtype=torch.float32)
    return CostContext(pose0=poses0, goal_xy=goal, goal_yaw=goal_yaw, u=u_t, pred=pred, people=people,
                       costmap=costmap, grid=grid, tau=tau, dt=DT, horizon=horizon, device=CPU, goal_v=goal_v)


def _workspace(poses: np.ndarray, accel: np.ndarray) -> Workspace:
    """A workspace holding K trajectories: poses (K, T, 3), accelerations (3, K, T)."""
    k, t, _ = poses.shape
    ws = Workspace.allocate(k, t, CPU)
    ws.x.copy_(torch.tensor(poses[:, :, 0]))
    ws.y.copy_(torch.tensor(poses[:, :, 1]))
    ws.yaw.copy_(torch.tensor(poses[:, :, 2]))
    ws.a.copy_(torch.tensor(accel))
    ws.v.zero_()
    return ws


def _three_forms(term: CostTerm, ctx: CostContext, poses: np.ndarray, accel: np.ndarray) -> np.ndarray:
    """(K,) costs from the eager batch, checked equal to the pure form and to the single form."""
    ws = _workspace(poses, accel)
    out = torch.zeros(poses.shape[0])
    term.bind(CPU)
    term.add_batch(ctx, ws, out)
    scal = {name: torch.tensor(v, dtype=torch.float32) for name, v in term.scalars(ctx).items()}
    pure = term.pure(ws.batch(), scal, term.tensors(ctx))
    one = np.array([term.one(ctx, poses[i], accel[:, i]) for i in range(poses.shape[0])])
    np.testing.assert_allclose(pure.numpy(), out.numpy(), rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(one, out.numpy(), rtol=1e-5, atol=1e-4)
    return out.numpy()


def _random(k: int, t: int, seed: int = 0, spread: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.uniform(-spread, spread, (k, t, 3)), rng.normal(0.0, 1.0, (3, k, t))


def test_the_registry_holds_the_built_in_terms_in_order() -> None:
    assert list(COST_TERMS)[:5] == ["tracking", "facing", "control", "obstacle", "cbf"]
    ctl = MPPICBF(MPPIConfig(samples=8, horizon=4))
    assert [t.name for t in ctl.terms][:5] == ["tracking", "facing", "control", "obstacle", "cbf"]
    assert [t.name for t in ctl.terms if t.safety] == ["obstacle", "cbf"]


def test_tracking_in_the_goal_frame() -> None:
    # goal at (1, 0) facing +y: an error of (+1, 0) in odom is 0 along the goal's x and -1 across it
    poses = np.array([[[2.0, 0.0, 0.0], [1.0, 1.0, 0.0]]])  # K=1, T=2
    accel = np.zeros((3, 1, 2))
    term = TrackingCost(w_x=50.0, w_y=10.0, frame="goal")
    got = _three_forms(term, _ctx(goal=(1.0, 0.0), goal_yaw=math.pi / 2), poses, accel)
    # step 1: e = (1, 0) -> (0, -1) goal frame: 10; step 2: e = (0, 1) -> (1, 0): 50
    assert got[0] == pytest.approx(60.0, rel=1e-5)
    odom = TrackingCost(w_x=50.0, w_y=10.0, frame="odom")
    assert _three_forms(odom, _ctx(goal=(1.0, 0.0), goal_yaw=math.pi / 2), poses, accel)[0] == pytest.approx(60.0)
    # in odom, step 1 is 50 and step 2 is 10: the same total here; twice e = (1, 0) tells them apart
    poses2 = np.array([[[2.0, 0.0, 0.0], [2.0, 0.0, 0.0]]])
    assert _three_forms(odom, _ctx(goal=(1.0, 0.0), goal_yaw=math.pi / 2), poses2, accel)[0] == pytest.approx(100.0)
    assert _three_forms(term, _ctx(goal=(1.0, 0.0), goal_yaw=math.pi / 2), poses2, accel)[0] == pytest.approx(20.0)
    poses3, accel3 = _random(16, 5, seed=1)
    _three_forms(term, _ctx(goal=(0.3, -0.2), goal_yaw=0.7, horizon=5), poses3, accel3)


def test_tracking_follows_a_moving_goal_over_the_horizon() -> None:
    # a goal at (0, 0) moving at (1, 0.5) m/s is at (dt, dt/2) after step 1 and (2 dt, dt) after step 2
    term = TrackingCost(w_x=50.0, w_y=10.0, frame="odom")
    moving = _ctx(goal=(0.0, 0.0), goal_v=(1.0, 0.5))
    on_it = np.array([[[DT, DT / 2, 0.0], [2 * DT, DT, 0.0]]])
    accel = np.zeros((3, 1, 2))
    assert _three_forms(term, moving, on_it, accel)[0] == pytest.approx(0.0, abs=1e-6)
    # standing on the goal's start is 50 (dt^2 + 4 dt^2) + 10 (dt^2 / 4 + dt^2) behind a moving goal
    still = np.zeros((1, 2, 3))
    assert _three_forms(term, moving, still, accel)[0] == pytest.approx((50 * 5 + 10 * 1.25) * DT * DT, rel=1e-5)
    assert _three_forms(term, _ctx(goal=(0.0, 0.0)), still, accel)[0] == pytest.approx(0.0)  # the paper's cost
    poses, accel5 = _random(16, 5, seed=2)
    _three_forms(TrackingCost(frame="goal"), _ctx(goal=(0.3, -0.2), goal_yaw=0.7, horizon=5, goal_v=(1.1, -0.2)),
                 poses, accel5)


def test_facing_leaves_its_constant_to_the_offset() -> None:
    poses = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, math.pi / 2]]])
    term = FacingCost(weight=2.0)
    ctx = _ctx(goal_yaw=0.0)
    got = _three_forms(term, ctx, poses, np.zeros((3, 1, 2)))
    # 2 (1 - cos 0) + 2 (1 - cos pi/2) = 2; the sums hold -2 (cos 0 + cos pi/2) = -2, offset 2 T = 4
    assert got[0] == pytest.approx(-2.0, abs=1e-6)
    assert got[0] + term.offset(ctx) == pytest.approx(2.0, abs=1e-6)
    assert not term.applies(_ctx(goal_yaw=None))
    assert term.one(_ctx(goal_yaw=None), poses[0], np.zeros((3, 2))) == 0.0
    assert term.scalars(_ctx(goal_yaw=None))["w"] == 0.0  # the fused path: a neutral weight
    poses3, accel3 = _random(16, 5, seed=2)
    _three_forms(term, _ctx(goal_yaw=-1.2, horizon=5), poses3, accel3)


def test_obstacle_counts_blocked_steps() -> None:
    cm = LocalCostmap.from_points(np.array([[1.0, 0.0]]), (0.0, 0.0))
    # step 1 on the obstacle, step 2 far from it, step 3 outside the map (free)
    poses = np.array([[[1.0, 0.0, 0.0], [-2.0, 2.0, 0.0], [40.0, 0.0, 0.0]]])
    term = ObstacleCost(weight=100.0)
    got = _three_forms(term, _ctx(costmap=cm, horizon=3), poses, np.zeros((3, 1, 3)))
    assert got[0] == pytest.approx(100.0)
    assert term.safety
    poses3, accel3 = _random(32, 6, seed=3, spread=2.0)
    got3 = _three_forms(term, _ctx(costmap=cm, horizon=6), poses3, accel3)
    assert got3.max() > 0.0  # some random poses hit it


def test_cbf_penalises_closing_in_faster_than_gamma_allows() -> None:
    # a still person at (2, 0), r = 1, gamma = 0.5; the robot starts at h0 = 4 - 1 = 3
    pred = np.array([[[2.0, 0.0]] * 3])  # (P=1, T+1=3, 2)
    poses = np.array([[[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]])  # h1 = 0 < 0.5 h0: violation 1.5; then h2 = 0 >= 0
    term = CBFCost(weight=10.0, gamma=0.5, radius=1.0)
    got = _three_forms(term, _ctx(pred=pred), poses, np.zeros((3, 1, 2)))
    assert got[0] == pytest.approx(15.0, rel=1e-5)
    assert term.safety
    moving = np.stack([np.array([[3.0 - 0.5 * i, 0.4 * i] for i in range(6)]),
                       np.array([[-1.0, 1.0 + 0.2 * i] for i in range(6)])])
    poses3, accel3 = _random(32, 5, seed=4, spread=1.5)
    got3 = _three_forms(CBFCost(), _ctx(pred=moving, horizon=5), poses3, accel3)
    assert got3.max() > 0.0


def test_control_is_smoothness_plus_the_mppi_term() -> None:
    u = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 2.0]])
    accel = np.array([[[2.0, 0.0]], [[0.0, 1.0]], [[0.0, 1.0]]])  # (3, K=1, T=2)
    term = ControlCost(w_acc=(0.5, 0.5, 0.2), temperature=4.0, noise_sigma=(2.0, 2.0, 2.0))
    ctx = _ctx(u=u)
    got = _three_forms(term, ctx, np.zeros((1, 2, 3)), accel)
    # smoothness: 0.5*4 + 0.5*1 + 0.2*1 = 2.7; MPPI: lambda/sigma^2 = 1, U.a = 1*2 + 2*1 = 4
    assert got[0] == pytest.approx(6.7, rel=1e-6)
    assert float(term.offset(ctx)) == pytest.approx(-(1.0 + 4.0))  # -lambda U Sigma^-1 U
    poses3, accel3 = _random(16, 5, seed=5)
    _three_forms(term, _ctx(u=np.random.default_rng(0).normal(size=(3, 5)), horizon=5), poses3, accel3)


def test_a_disabled_term_is_not_summed() -> None:
    cfg = MPPIConfig(samples=64, horizon=10)
    terms = [cls.from_config(cfg) for cls in COST_TERMS.values()]
    for term in terms:
        if term.name == "tracking":
            term.enabled = False
    ctl = MPPICBF(cfg, terms=terms)
    assert "tracking" not in [t.name for t in ctl._active]
    res = ctl.command(RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0), Goal(3.0, 0.0))
    assert abs(res.command.vx) < 0.5  # nothing pulls it to the goal


class StayLeftCost(CostTerm):
    """A new term from outside the package: ``weight`` per step spent right of the line y = y_line."""

    name = "test_stay_left"
    SCALARS = ("w", "y_line")

    def __init__(self, weight: float = 500.0, y_line: float = 0.0, enabled: bool = True) -> None:
        super().__init__(weight, enabled)
        self.y_line = y_line

    def scalars(self, ctx: CostContext) -> dict[str, float]:
        return {"w": self.weight, "y_line": self.y_line}

    def pure(self, r: Rollout, s: Scalars, t: Mapping[str, torch.Tensor]) -> torch.Tensor:
        return s["w"] * (r.y < s["y_line"]).to(r.y.dtype).sum(dim=1)

    def one(self, ctx: CostContext, poses: np.ndarray, accel: np.ndarray) -> float:
        return self.weight * float(np.count_nonzero(poses[:, 1] < self.y_line))


@pytest.fixture()
def stay_left() -> Iterator[type[CostTerm]]:
    register_cost_term(StayLeftCost)
    try:
        yield StayLeftCost
    finally:
        unregister_cost_term(StayLeftCost.name)


def _plan(ctl: MPPICBF) -> np.ndarray:
    """The plan after a few ticks towards a goal to the right (y < 0) of the robot."""
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0)
    res = None
    for i in range(5):
        res = ctl.command(RobotState(t=0.1 * i, x=robot.x, y=robot.y, yaw=0.0), Goal(3.0, -1.5, 0.0))
    assert res is not None
    return res.trajectory


def test_a_new_term_registered_from_outside_changes_the_plan(stay_left: type[CostTerm]) -> None:
    cfg = MPPIConfig(samples=400, horizon=20)
    with_it = MPPICBF(cfg)  # built after registering: sums the new term
    assert "test_stay_left" in [t.name for t in with_it.terms]
    ctx = _ctx(horizon=3)
    term = StayLeftCost()
    _three_forms(term, ctx, np.array([[[0.0, -1.0, 0.0], [0.0, 1.0, 0.0], [0.0, -0.1, 0.0]]]),
                 np.zeros((3, 1, 3)))  # the default eager form evaluates the pure one
    unregister_cost_term(StayLeftCost.name)
    without = MPPICBF(cfg)
    assert "test_stay_left" not in [t.name for t in without.terms]
    plan_with, plan_without = _plan(with_it), _plan(without)
    assert plan_without[:, 1].min() < -0.5  # heads for the goal on the right
    assert plan_with[:, 1].min() > -0.05  # keeps left of y = 0 all along
    # the fused path sums it too
    fused = MPPICBF(cfg, terms=[*MPPICBF(cfg).terms, StayLeftCost()])
    fused._fused = fused._batch_fn
    assert _plan(fused)[:, 1].min() > -0.05


def test_registering_checks_the_class() -> None:
    with pytest.raises(TypeError):
        register_cost_term(int)  # type: ignore[arg-type]

    class Nameless(CostTerm):
        pass

    with pytest.raises(ValueError, match="no name"):
        register_cost_term(Nameless)

    class Clash(CostTerm):
        name = "tracking"

    with pytest.raises(ValueError, match="already registered"):
        register_cost_term(Clash)
    assert COST_TERMS["tracking"] is TrackingCost
