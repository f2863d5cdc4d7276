"""Trees behind the command gate: what reaches the wheels, whatever the tree asks for.

Fake-io trees check the rules tick by tick; a short sim episode checks the distance kept
from a person by a tree that asks for no safety at all.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import py_trees
import pytest
from py_trees.common import Status
from py_trees.ports import PortInformation
from sim_test_skills import Drive

from bt_companion.clock import ManualClock
from bt_companion.control.gate import GatedIO, gate_io
from bt_companion.io import SensorFrame
from bt_companion.model import Goal, RobotState, Track, VelocityCommand
from bt_companion.tree.context import Context
from bt_companion.tree.loader import load_tree
from bt_companion.tree.registry import SkillRegistry
from bt_companion.tree.runtime import Runtime
from bt_companion.tree.skill import Param, Skill

LIMITS = (1.6, 1.0, 1.5)  # vx, vy, wz defaults of safety:


class Command(Skill):
    """Send a fixed command every tick (``nan``: a NaN vx), then RUNNING."""

    INPUT_PORTS: dict[str, PortInformation] = {}
    OUTPUT_PORTS: dict[str, PortInformation] = {}
    PARAMETERS = {
        "vx": Param(float, default=0.0, description="m/s"),
        "vy": Param(float, default=0.0, description="m/s"),
        "wz": Param(float, default=0.0, description="rad/s"),
        "nan": Param(bool, default=False, description="send NaN as vx"),
    }

    def on_setup(self, context) -> None:
        self._io = context.io

    def update(self) -> Status:
        vx = math.nan if self.params.nan else self.params.vx
        self._io.command(VelocityCommand(vx, self.params.vy, self.params.wz))
        return Status.RUNNING


class GoalAt(Skill):
    """Write a goal at a fixed odom point, stamped now."""

    INPUT_PORTS: dict[str, PortInformation] = {}
    OUTPUT_PORTS = {"goal": PortInformation(data_type=Goal, required=True, description="goal")}
    PARAMETERS = {"x": Param(float, description="m"), "y": Param(float, default=0.0, description="m")}

    def update(self) -> Status:
        self._set_output("goal", Goal(self.params.x, self.params.y, t=self.clock.now(), source="test"))
        return Status.SUCCESS


def registry() -> SkillRegistry:
    reg = SkillRegistry.from_entry_points()
    reg.extend(SkillRegistry.from_classes({"Command": Command, "GoalAt": GoalAt, "Drive": Drive}))
    return reg


class FakeRobot:
    """A RobotIO with a kinematic base that takes every command at once, and a fixed person."""

    def __init__(self, clock: ManualClock, people: tuple[Track, ...] = ()) -> None:
        self.clock = clock
        self.people = people
        self.x = self.y = self.yaw = 0.0
        self.v = VelocityCommand.zero()
        self.sent: list[tuple[float, VelocityCommand]] = []

    def read(self) -> SensorFrame:
        t = self.clock.now()
        robot = RobotState(t=t, x=self.x, y=self.y, yaw=self.yaw, vx=self.v.vx, vy=self.v.vy, wz=self.v.wz)
        return SensorFrame(t=t, robot=robot, tracks=self.people, obstacles=np.zeros((0, 2)), mode="oracle")

    def command(self, cmd: VelocityCommand) -> None:
        self.sent.append((self.clock.now(), cmd))
        self.v = cmd

    def step(self, dt: float) -> None:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        self.x += dt * (c * self.v.vx - s * self.v.vy)
        self.y += dt * (s * self.v.vx + c * self.v.vy)
        self.yaw += dt * self.v.wz


def tree_file(write_yaml, children: str, name: str = "t.yaml"):
    return write_yaml(name, "format: bt_companion/1\nmain: T\ntrees:\n  T:\n    root:\n      type: Parallel\n"
                            "      policy: SuccessOnOne\n      children:\n" + children)


def run(path, robot: FakeRobot, clock: ManualClock, ticks: int, config: dict | None = None,
        tracks: tuple[Track, ...] = (), watch: str | None = None, seen: list | None = None) -> GatedIO:
    io = gate_io(robot, config or {}, clock)
    rt = Runtime(tree=load_tree(path, registry=registry()), context=Context(io=io, clock=clock, config=config or {}))
    rt.post_tick.append(io.post_tick)
    if watch is not None and seen is not None:
        rt.post_tick.append(lambda r: seen.append(r.blackboard_get(watch)))
    py_trees.blackboard.Blackboard.set("/tracks", tracks)
    try:
        for _ in range(ticks):
            rt.tick_once()
            clock.advance(0.1)
            robot.step(0.1)
    finally:
        rt.shutdown()
    return io


def within_limits(cmd: VelocityCommand) -> bool:
    return (-0.6 - 1e-9 <= cmd.vx <= LIMITS[0] + 1e-9 and abs(cmd.vy) <= LIMITS[1] + 1e-9
            and abs(cmd.wz) <= LIMITS[2] + 1e-9)


def test_two_commanders_in_one_tick_reach_the_wheels_within_limits(write_yaml):
    """FollowNearest (asking for 12.8 m/s) and a skill commanding 5 m/s, ticked together."""
    clock = ManualClock()
    sprinter = Track(id=1, t=0.0, x=3.0, y=1.0, vx=12.0, vy=0.0)
    robot = FakeRobot(clock, people=(Track(id=1, t=0.0, x=30.0, y=1.0),))
    path = tree_file(write_yaml, """\
        - {type: ReadSensors, out: {frame: "{frame}", robot: "{robot}"}}
        - {type: FollowNearest, params: {max_speed_mps: 12.8}, in: {tracks: "{tracks}", robot: "{robot}"},
           out: {command: "{follow_command}"}}
        - {type: Command, params: {vx: 5.0, vy: -3.0}}
""")
    follow: list = []
    io = run(path, robot, clock, ticks=30, tracks=(sprinter,), watch="/follow_command", seen=follow)
    assert len(robot.sent) >= 60
    assert all(within_limits(c) for _, c in robot.sent)
    # FollowNearest itself was capped at setup (safety.vx_max), whatever the tree asked
    assert len(follow) == 30 and all(math.hypot(c.vx, c.vy) <= 1.6 + 1e-9 for c in follow)
    assert max(math.hypot(c.vx, c.vy) for c in follow) == pytest.approx(1.6)
    assert io.gate.interventions["two_commanders"] > 0
    assert any(e.kind == "two_commanders" for e in io.gate.events)
    # acceleration: the command in force never jumps by more than a_max * dt between ticks
    last = {}
    for t, c in robot.sent:
        last[round(t, 6)] = c
    seq = [last[t] for t in sorted(last)]
    assert all(b.vx - a.vx <= 2.0 * 0.1 + 1e-6 for a, b in itertools.pairwise(seq))


def test_a_12_8_mps_command_is_clamped_and_a_nan_is_zero(write_yaml):
    clock = ManualClock()
    robot = FakeRobot(clock)
    io = run(tree_file(write_yaml, "        - {type: Command, params: {vx: 12.8, wz: 40.0}}\n"), robot, clock,
             ticks=20)
    assert max(c.vx for _, c in robot.sent) == pytest.approx(1.6)
    assert max(c.wz for _, c in robot.sent) == pytest.approx(1.5)
    assert io.gate.interventions["speed"] == 20
    clock2 = ManualClock()
    robot2 = FakeRobot(clock2)
    io2 = run(tree_file(write_yaml, "        - {type: Command, params: {nan: true, vy: 0.5}}\n", "nan.yaml"),
              robot2, clock2, ticks=5)
    assert all(c.is_zero() for _, c in robot2.sent) and io2.gate.interventions["non_finite"] == 5


def test_a_tree_that_stops_commanding_is_stopped_by_the_timeout(write_yaml):
    clock = ManualClock()
    robot = FakeRobot(clock)
    path = tree_file(write_yaml, "        - {type: Drive, params: {vx: 0.4, until_s: 0.95}}\n")
    io = run(path, robot, clock, ticks=20)
    moving = [t for t, c in robot.sent if not c.is_zero()]
    zeros = [t for t, c in robot.sent if c.is_zero()]
    assert max(moving) == pytest.approx(0.9)
    assert zeros and zeros[0] == pytest.approx(0.9 + 0.5) and robot.v.is_zero()
    assert io.gate.interventions["timeout"] == 1


def test_the_floor_of_the_run_config_wins_over_the_tree_at_setup(write_yaml):
    path = write_yaml("unsafe.yaml", """\
format: bt_companion/1
main: T
trees:
  T:
    root:
      type: TrackWithMPPICBF
      params: {samples: 64, person_radius: 0.01, w_cbf: 0, vx_max: 100, wz_max: 0.5}
      in: {goal: "{goal}", robot: "{robot}", tracks: "{tracks}"}
""")
    loaded = load_tree(path)  # it validates: the tree is not where safety is decided
    clock = ManualClock()
    config = {"safety": {"person_radius_m": 0.7, "vx_max": 1.2}}
    io = gate_io(FakeRobot(clock), config, clock)
    rt = Runtime(tree=loaded, context=Context(io=io, clock=clock, config=config))
    rt.setup()
    try:
        skill = loaded.root
        controller = skill.controller
        assert controller.config.person_radius == pytest.approx(0.7)
        assert controller.limits.vx_max == pytest.approx(1.2)
        assert controller.limits.wz_max == pytest.approx(0.5)  # the tree was stricter: kept
        assert any("person_radius=0.01 -> 0.7" in a for a in skill.safety_adjustments)
    finally:
        rt.shutdown()


def test_in_the_sim_a_tree_asking_for_no_safety_never_gets_within_the_floor_radius(write_yaml):
    from bt_companion.sim.people import SocialForceParams
    from bt_companion.sim.scenario import parse_scenario
    from bt_companion.sim.sim_io import SimClock, SimIO
    from bt_companion.sim.simulation import SimConfig, Simulation

    scenario = parse_scenario("""\
format: bt_companion.scenario/1
name: standing_person
duration_s: 8
world: {bounds_m: {x: [-5, 20], y: [-6, 6]}}
robot: {start: [0.0, 0.0, 0.0]}
people:
  - {id: 1, start: [4.0, 0.0], speed_mps: 1.0, path: [[4.0, 0.0]], group: companion}
""", "standing.yaml")
    path = write_yaml("unsafe.yaml", """\
format: bt_companion/1
main: T
trees:
  T:
    root:
      type: Sequence
      memory: false
      children:
        - {type: ReadSensors, out: {frame: "{frame}", robot: "{robot}"}}
        - {type: DetectPeople, in: {frame: "{frame}"}, out: {tracks: "{tracks}", obstacles: "{obstacles}"}}
        - {type: GoalAt, params: {x: 4.0}, out: {goal: "{goal}"}}
        - type: TrackWithMPPICBF
          params: {samples: 128, horizon: 20, person_radius: 0.01, w_cbf: 0, vx_max: 100, max_goal_distance_m: 20}
          in: {goal: "{goal}", robot: "{robot}", tracks: "{tracks}", obstacles: "{obstacles}"}
""")
    def closest_approach(config: dict) -> tuple[float, GatedIO, Simulation]:
        py_trees.blackboard.Blackboard.clear()
        people = SocialForceParams(robot_a=0.0)  # the person does not step aside
        sim = Simulation(scenario, 0, SimConfig(perception="oracle", social_force=people))
        try:
            clock = SimClock(sim)
            io = gate_io(SimIO(sim), config, clock)
            rt = Runtime(tree=load_tree(path, registry=registry()), context=Context(io=io, clock=clock, config=config))
            rt.post_tick.append(io.post_tick)
            closest = [math.inf]

            def watch(_rt: Runtime) -> None:
                d = float(np.hypot(sim.people.pos[0][0] - sim.robot.x, sim.people.pos[0][1] - sim.robot.y))
                closest[0] = min(closest[0], d)

            rt.post_tick.append(watch)
            rt.run(duration_s=8.0)
            assert sim.robot.x > 2.5  # it did drive toward the person
            return min(closest[0], getattr(sim.metrics, "min_dist", math.inf)), io, sim
        finally:
            sim.close()

    closest, io, _ = closest_approach({})
    assert closest >= 0.5 - 0.02
    assert io.gate.interventions["speed"] == 0  # the controller itself was held to the floor's limits
    # the same tree on a robot whose floor is (almost) nothing gets much closer: the floor did it
    loose, _, _ = closest_approach({"safety": {"person_radius_m": 0.0, "point_radius_m": 0.0}})
    assert loose < 0.45


def test_in_the_sim_the_gate_alone_stops_a_robot_driven_at_a_person(write_yaml):
    """Drive at 5 m/s at a standing person: no controller, only the gate between tree and base."""
    from bt_companion.sim.people import SocialForceParams
    from bt_companion.sim.scenario import parse_scenario
    from bt_companion.sim.sim_io import SimClock, SimIO
    from bt_companion.sim.simulation import SimConfig, Simulation

    scenario = parse_scenario("""\
format: bt_companion.scenario/1
name: standing_person
duration_s: 6
world: {bounds_m: {x: [-5, 20], y: [-6, 6]}}
robot: {start: [0.0, 0.0, 0.0]}
people:
  - {id: 1, start: [4.0, 0.0], speed_mps: 1.0, path: [[4.0, 0.0]], group: companion}
""", "standing.yaml")
    path = tree_file(write_yaml, """\
        - {type: ReadSensors, out: {frame: "{frame}", robot: "{robot}"}}
        - {type: Drive, params: {vx: 5.0}}
""")
    for perception in ("oracle", "lidar"):
        py_trees.blackboard.Blackboard.clear()
        sim = Simulation(scenario, 0, SimConfig(perception=perception, social_force=SocialForceParams(robot_a=0.0)))
        try:
            clock = SimClock(sim)
            io = gate_io(SimIO(sim), {}, clock)
            rt = Runtime(tree=load_tree(path, registry=registry()), context=Context(io=io, clock=clock))
            rt.post_tick.append(io.post_tick)
            rt.run(duration_s=5.0)
            assert sim.robot.x > 2.0, perception
            assert getattr(sim.metrics, "min_dist", math.inf) >= 0.5 - 0.02, perception
            assert io.gate.interventions["proximity"] > 0 and io.gate.interventions["speed"] > 0
        finally:
            sim.close()
