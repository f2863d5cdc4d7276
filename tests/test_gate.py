"""The command gate's rules on hand-made frames and commands (no tree, no sim)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bt_companion.clock import ManualClock
from bt_companion.control.gate import (
    FROZEN_HOLD_S,
    KINDS,
    CommandGate,
    GateConfig,
    GatedIO,
    gate_config_from,
    gate_io,
    safety_config,
)
from bt_companion.errors import ConfigError
from bt_companion.io import SensorExtrinsic, SensorFrame
from bt_companion.model import RobotState, Track, VelocityCommand

NO_ACCEL = dict(ax_max=1e3, ay_max=1e3, aw_max=1e3)  # isolate a rule from the acceleration limit


def frame(t: float = 0.0, *, odom_t: float | None = None, x: float = 0.0, y: float = 0.0, yaw: float = 0.0,
          vx: float = 0.0, vy: float = 0.0, tracks=(), points=None, points_t=None, obstacles=None,
          mode: str = "oracle", extrinsic: SensorExtrinsic | None = None) -> SensorFrame:
    robot = RobotState(t=t if odom_t is None else odom_t, x=x, y=y, yaw=yaw, vx=vx, vy=vy)
    return SensorFrame(t=t, robot=robot, points=points, points_t=points_t, tracks=tuple(tracks),
                       obstacles=obstacles, mode=mode, extrinsic=extrinsic or SensorExtrinsic())


def person(x: float, y: float, t: float = 0.0, pid: int = 1) -> Track:
    return Track(id=pid, t=t, x=x, y=y)


def gate(frame_: SensorFrame | None = None, **cfg) -> CommandGate:
    g = CommandGate(GateConfig(**cfg))
    g.observe(frame_ if frame_ is not None else frame())
    return g


def cmd(vx: float = 0.0, vy: float = 0.0, wz: float = 0.0) -> VelocityCommand:
    return VelocityCommand(vx, vy, wz)


def approx(c: VelocityCommand):
    return pytest.approx((c.vx, c.vy, c.wz), abs=1e-9)


# -- non-finite, speed, acceleration -------------------------------------------------------------
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_component_zeroes_the_whole_command(bad):
    g = gate(**NO_ACCEL)
    out = g.filter(cmd(0.5, bad, 0.2), now=0.0)
    assert out.is_zero()
    assert g.interventions["non_finite"] == 1 and g.events[-1].kind == "non_finite"
    assert math.isnan(g.events[-1].before.vy) or math.isinf(g.events[-1].before.vy)


def test_speed_is_clamped_per_axis_to_the_config():
    g = gate(**NO_ACCEL)
    assert approx(g.filter(cmd(12.8, -5.0, 9.0), 0.0)) == (1.6, -1.0, 1.5)
    assert approx(g.filter(cmd(-1e9, 0.0, -1e9), 0.1)) == (-0.6, 0.0, -1.5)
    assert g.interventions["speed"] == 2
    assert approx(g.filter(cmd(1.0, 0.5, 0.3), 0.2)) == (1.0, 0.5, 0.3)  # within limits: untouched
    assert g.interventions["speed"] == 2
    tight = gate(vx_max=0.5, **NO_ACCEL)
    assert tight.filter(cmd(1.0), 0.0).vx == pytest.approx(0.5)


def test_speeding_up_is_limited_but_braking_is_not():
    g = gate(ax_max=1.0, ay_max=1.0, aw_max=2.0, max_data_age_s=10.0)
    assert g.filter(cmd(1.0), 0.0).vx == pytest.approx(0.2)  # first command: a_max * accel_step_max_s (0.2 s)
    assert g.filter(cmd(1.0), 0.1).vx == pytest.approx(0.3)
    assert g.filter(cmd(1.0), 0.2).vx == pytest.approx(0.4)
    assert g.interventions["accel"] == 3
    assert g.filter(cmd(0.0), 0.3).vx == 0.0  # a brake goes through at once
    g.filter(cmd(0.4), 0.4)
    assert g.filter(cmd(-0.6), 0.5).vx == pytest.approx(-0.1)  # reversing: free to zero, limited beyond
    assert g.filter(cmd(0.0, 0.0, 1.5), 0.6).wz == pytest.approx(0.2)


def test_a_long_pause_does_not_credit_a_big_jump():
    g = gate(ax_max=1.0, max_data_age_s=100.0)
    g.filter(cmd(0.0), 0.0)
    assert g.filter(cmd(1.5), 10.0).vx == pytest.approx(0.2)  # at most accel_step_max_s of acceleration


# -- stale data ----------------------------------------------------------------------------------
def test_no_frame_means_zero():
    g = CommandGate(GateConfig(**NO_ACCEL))
    assert g.filter(cmd(0.5), 0.0).is_zero() and g.events[-1].kind == "stale"
    assert "no sensor frame" in g.events[-1].detail


@pytest.mark.parametrize(("odom_t", "why"), [(0.0, "old"), (1.2, "future")])
def test_old_or_future_odometry_is_stale(odom_t, why):
    g = gate(frame(1.0, odom_t=odom_t if why == "future" else 0.4), **NO_ACCEL)
    out = g.filter(cmd(0.5), 1.0)
    assert out.is_zero() and g.interventions["stale"] == 1
    assert ("in the future" if why == "future" else "s old") in g.events[-1].detail


def test_small_clock_skew_is_tolerated():
    g = gate(frame(1.0, odom_t=1.04), **NO_ACCEL)
    assert g.filter(cmd(0.5), 1.0).vx == pytest.approx(0.5)
    g = gate(frame(1.0, odom_t=0.6), **NO_ACCEL)
    assert g.filter(cmd(0.5), 1.0).vx == pytest.approx(0.5)


def test_lidar_frame_without_a_scan_or_with_an_old_one_is_stale():
    g = gate(frame(1.0, mode="lidar"), **NO_ACCEL)
    assert g.filter(cmd(0.5), 1.0).is_zero() and "no LiDAR scan" in g.events[-1].detail
    far = np.array([[9.0, 0.0, 0.0]], dtype=np.float32)
    g = gate(frame(1.0, mode="lidar", points=far, points_t=0.3), **NO_ACCEL)
    assert g.filter(cmd(0.5), 1.0).is_zero() and "scan is 0.70 s old" in g.events[-1].detail
    g = gate(frame(1.0, mode="ros", points=far, points_t=1.3), **NO_ACCEL)
    assert g.filter(cmd(0.5), 1.0).is_zero() and "scan is stamped 0.30 s in the future" in g.events[-1].detail
    g = gate(frame(1.0, mode="lidar", points=far, points_t=0.9), **NO_ACCEL)
    assert g.filter(cmd(0.5), 1.0).vx == pytest.approx(0.5)


def test_frozen_odometry_stamped_in_the_future_zeroes_within_0_2_s():
    """odom_freeze from t = 1 s: the pose stops changing, its stamps come 0.2 s from the future."""
    g = CommandGate(GateConfig(**NO_ACCEL))
    sent = []
    for k in range(30):
        now = 0.05 * k
        frozen = now >= 1.0
        g.observe(frame(now, odom_t=now + 0.2 if frozen else now, x=1.0 if frozen else now * 0.5))
        sent.append((now, g.filter(cmd(0.5), now)))
        g.on_tick(now)
    assert all(c.vx == pytest.approx(0.5) for t, c in sent if t < 1.0)
    assert all(c.is_zero() for t, c in sent if t >= 1.0 + 0.2 - 1e-9)
    assert g.interventions["stale"] > 0 and "in the future" in g.events[-1].detail


def test_odometry_that_stops_coming_is_stale_after_max_data_age():
    g = CommandGate(GateConfig(**NO_ACCEL))
    out = []
    for k in range(20):
        now = 0.1 * k
        g.observe(frame(now, odom_t=min(now, 0.5), x=0.5 * min(now, 0.5)))  # the last odometry is from 0.5 s
        out.append((now, g.filter(cmd(0.5), now)))
        g.on_tick(now)
    assert all(not c.is_zero() for t, c in out if t <= 1.0 + 1e-9)
    assert all(c.is_zero() for t, c in out if t > 1.0 + 1e-9)


def test_a_pose_that_never_changes_while_driving_is_frozen_odometry_even_with_fresh_stamps():
    """odom_freeze without future stamps: fresh stamps, the same pose from 1.0 to 3.5 s; told to drive."""
    g = CommandGate(GateConfig(**NO_ACCEL))
    moving = {}
    for k in range(50):
        now = round(0.1 * k, 1)
        frozen = 1.0 <= now < 3.5
        g.observe(frame(now, x=0.5 if frozen else 0.5 * now))
        moving[now] = not g.filter(cmd(0.5), now).is_zero()
        g.on_tick(now)
    assert all(moving[t] for t in moving if t <= 1.5)  # within max_data_age of the freeze
    assert not any(moving[t] for t in moving if 1.6 <= t < 1.6 + FROZEN_HOLD_S)  # stopped and held
    assert "odometry frozen" in next(e.detail for e in g.events if e.kind == "stale")
    assert moving[2.6] and not any(moving[t] for t in (3.3, 3.4))  # tries again; still frozen: stopped
    assert all(moving[t] for t in moving if t >= 3.5)  # the pose moves again: released


def test_a_robot_at_rest_may_start():
    g = CommandGate(GateConfig(**NO_ACCEL))
    for k in range(10):  # standing still, no command: nothing is frozen
        g.observe(frame(0.1 * k))
        g.on_tick(0.1 * k)
    g.observe(frame(1.0))
    assert g.filter(cmd(0.5), 1.0).vx == pytest.approx(0.5)


# -- proximity -----------------------------------------------------------------------------------
def test_brakes_toward_a_person_inside_the_stop_radius_but_lets_it_move_away():
    g = gate(frame(tracks=[person(0.4, 0.0)]), **NO_ACCEL)
    assert g.filter(cmd(0.5), 0.0).is_zero()
    assert g.events[-1].kind == "proximity" and "nearest 0.40 m" in g.events[-1].detail
    assert g.filter(cmd(-0.5), 0.1).vx == pytest.approx(-0.5)  # away: allowed
    out = g.filter(cmd(0.5, 0.5, 0.3), 0.2)  # diagonal: only the sideways part is left
    assert approx(out) == (0.0, 0.5, 0.3)


def test_a_person_behind_or_far_does_not_stop_the_robot():
    g = gate(frame(tracks=[person(-0.4, 0.0), person(3.0, 0.0, pid=2)]), **NO_ACCEL)
    assert g.filter(cmd(0.5), 0.0).vx == pytest.approx(0.5)
    assert g.interventions["proximity"] == 0


def test_braking_distance_grows_the_zone_with_speed():
    # 0.9 m ahead: outside 0.5 m at rest, inside 0.5 + 1.5 * 0.1 + 1.5^2 / 3 = 1.4 m at 1.5 m/s
    at_rest = gate(frame(tracks=[person(0.9, 0.0)]), **NO_ACCEL)
    assert at_rest.filter(cmd(0.2), 0.0).vx == pytest.approx(0.2)
    moving = gate(frame(tracks=[person(0.9, 0.0)], vx=1.5), **NO_ACCEL)
    assert moving.filter(cmd(1.5), 0.0).is_zero()


def test_points_are_checked_in_odom_with_the_robot_pose_and_the_mount():
    # the robot at (2, 1) facing +y; the LiDAR mounted 0.2 m forward and turned by 90 deg to the left
    ext = SensorExtrinsic(x=0.2, y=0.0, z=0.4, yaw=math.pi / 2)
    # a point 0.2 m along the sensor's -y axis = 0.2 m to the robot's right of the sensor ... in
    # the body frame: sensor at (0.2, 0); sensor x is body y, so sensor (0, -0.2) is body (0.4, 0)
    pts = np.array([[0.0, -0.2, 0.0]], dtype=np.float32)
    f = frame(1.0, x=2.0, y=1.0, yaw=math.pi / 2, points=pts, points_t=1.0, mode="lidar", extrinsic=ext)
    g = gate(f, **NO_ACCEL)
    assert g.filter(cmd(0.3), 1.0).is_zero()  # straight at it
    g.on_tick(1.0)
    assert g.filter(cmd(0.0, 0.3), 1.05).vy == pytest.approx(0.3)  # sideways past it


def test_ground_and_overhead_points_are_ignored():
    pts = np.array([[0.3, 0.0, -0.38], [0.3, 0.0, 1.8], [0.3, 0.0, np.nan]], dtype=np.float32)  # z + 0.4 mount
    g = gate(frame(1.0, points=pts, points_t=1.0, mode="lidar"), **NO_ACCEL)
    assert g.filter(cmd(0.3), 1.0).vx == pytest.approx(0.3)
    wall = np.array([[0.3, 0.0, 0.2]], dtype=np.float32)
    g = gate(frame(1.0, points=wall, points_t=1.0, mode="lidar"), **NO_ACCEL)
    assert g.filter(cmd(0.3), 1.0).is_zero()


def test_obstacle_points_and_a_corner_leave_only_motion_away():
    # obstacles front and left: forward, left and forward-left are blocked; back-right is free
    obstacles = np.array([[0.4, 0.0], [0.0, 0.4]])
    g = gate(frame(obstacles=obstacles), **NO_ACCEL)
    assert g.filter(cmd(0.5, 0.5), 0.0).is_zero()
    out = g.filter(cmd(0.5, -0.5), 0.1)  # forward-right: the forward part goes
    assert approx(out) == (0.0, -0.5, 0.0)
    assert approx(g.filter(cmd(-0.3, -0.3), 0.2)) == (-0.3, -0.3, 0.0)


def test_nan_tracks_are_dropped_not_trusted():
    g = gate(frame(tracks=[Track(id=1, t=0.0, x=math.nan, y=0.0), person(0.3, 0.0, pid=2)]), **NO_ACCEL)
    assert g.filter(cmd(0.5), 0.0).is_zero()


def test_a_person_whose_track_turns_nan_is_still_in_the_way():
    g = gate(frame(0.0, tracks=[Track(id=1, t=0.0, x=0.7, y=0.0, vx=-0.5)]), **NO_ACCEL)
    for k in range(1, 8):  # beyond memory_s: only the held track (predicted at -0.5 m/s) is left
        g.observe(frame(0.1 * k, tracks=[Track(id=1, t=0.1 * k, x=math.nan, y=0.0)]))
    assert g.filter(cmd(0.5), 0.7).is_zero()
    assert "nearest 0.35 m" in g.events[-1].detail


# -- the collision monitor -----------------------------------------------------------------------
def test_the_monitor_brakes_a_standing_command_when_a_fresh_frame_shows_someone_close():
    g = gate(frame(0.0), **NO_ACCEL)
    assert g.filter(cmd(0.8, 0.3), 0.0).vx == pytest.approx(0.8)
    g.observe(frame(0.1))
    assert g.monitor(0.1) is None  # nothing near: the standing command stays
    g.observe(frame(0.05, tracks=[person(0.8, 0.0)]))
    assert g.monitor(0.05) is None  # younger than reaction_s: the command's own check allows for this
    g.observe(frame(0.2, tracks=[person(0.8, 0.0)]))
    braked = g.monitor(0.2)
    assert braked is not None and approx(braked) == (0.0, 0.3, 0.0)  # only the sideways part is left
    assert g.events[-1].kind == "proximity" and g.events[-1].detail.startswith("monitor: ")
    assert approx(g.last_sent) == (0.0, 0.3, 0.0) and g.last_sent_t == 0.0  # the timeout counts from the tree
    assert g.monitor(0.3) is None  # already braked: nothing more to send


def test_a_tree_commanding_at_the_instant_the_monitor_braked_is_not_held_back_by_the_brake():
    g = gate(frame(0.0, vx=1.2))
    for k in range(7):  # up to (1.2, 0.5) within the acceleration limit
        g.observe(frame(0.1 * k, x=0.12 * k, vx=1.2))
        g.filter(cmd(1.2, 0.5), 0.1 * k)
        g.on_tick(0.1 * k)
    assert approx(g.last_sent) == (1.2, 0.5, 0.0)
    # someone ahead and to the left: the standing command closes on them, so the monitor brakes
    g.observe(frame(0.7, x=0.84, vx=1.2, tracks=[person(1.84, 0.6)]))
    braked = g.monitor(0.7)
    assert braked is not None and braked.vx < 0.2
    # the tree, at the same instant, steers right, away from them: its own check lets that pass,
    # and the acceleration limit counts from 1.2 m/s (the base has not slowed yet), not from the brake
    out = g.filter(cmd(1.2, -0.5), 0.7)
    assert out.vx == pytest.approx(1.2) and out.vy == pytest.approx(-0.2)  # vy: a reversal, 0.2 a tick


def test_a_person_walking_toward_the_robot_widens_the_stop_zone():
    still = gate(frame(tracks=[person(1.4, 0.0)]), **NO_ACCEL)
    assert still.filter(cmd(1.0), 0.0).vx == pytest.approx(1.0)  # 0.6 + 0.1 + 0.33 < 1.4
    coming = gate(frame(tracks=[Track(id=1, t=0.0, x=1.4, y=0.0, vx=-1.2)]), **NO_ACCEL)
    assert coming.filter(cmd(1.0), 0.0).is_zero()  # they walk 1.2 * 0.77 s more while it brakes
    going = gate(frame(tracks=[Track(id=1, t=0.0, x=1.4, y=0.0, vx=1.2)]), **NO_ACCEL)
    assert going.filter(cmd(1.0), 0.0).vx == pytest.approx(1.0)


def test_the_monitor_zeroes_on_stale_data_and_on_timeout_but_marks_no_instant():
    g = gate(frame(0.0), **NO_ACCEL)
    g.filter(cmd(0.5), 0.0)
    g.observe(frame(0.4, odom_t=-0.2))  # odometry 0.6 s old (limit 0.5 s)
    out = g.monitor(0.4)
    assert out is not None and out.is_zero() and g.events[-1].kind == "stale"
    assert g.monitor(0.45) is None  # standing still: nothing to judge
    assert g._ticks == 0  # the monitor marks no instant: two commands of one tick stay one instant
    h = gate(frame(0.0), **NO_ACCEL)
    h.filter(cmd(0.5), 0.0)
    h.observe(frame(0.6))
    timed_out = h.monitor(0.6)  # no command for 0.6 s (limit 0.5 s): the monitor's timer sends zero too
    assert timed_out is not None and timed_out.is_zero() and h.events[-1].kind == "timeout"
    assert h.on_tick(0.7) is None and h.interventions["timeout"] == 1  # once


def test_gated_io_monitor_reads_a_fresh_frame_and_sends_only_a_brake():
    clock = ManualClock()
    backend = FakeIO(frame(0.0))
    io = gate_io(backend, {"safety": {"ax_max": 100.0}}, clock)
    io.command(cmd(1.0))
    sent = len(backend.sent)
    clock.set(0.1)
    backend.frame = frame(0.1)
    io.monitor()
    assert len(backend.sent) == sent and backend.reads == 2  # read, judged, nothing to send
    clock.set(0.2)
    backend.frame = frame(0.2, tracks=[person(0.8, 0.0)])
    io.monitor()
    assert backend.sent[-1].is_zero() and len(backend.sent) == sent + 1


# -- several commanders, timeout -----------------------------------------------------------------
def test_a_later_command_in_the_same_instant_may_only_be_more_conservative():
    g = gate(**NO_ACCEL)
    assert g.filter(cmd(0.5, 0.2, 0.1), 0.0).vx == pytest.approx(0.5)
    out = g.filter(cmd(1.5, -0.2, 0.05), 0.0)  # faster, the other way sideways, slower turn
    assert approx(out) == (0.5, 0.0, 0.05)
    assert g.events[-1].kind == "two_commanders" and "more conservative" in g.events[-1].detail
    assert g.filter(cmd(0.0), 0.0).is_zero()  # a stop always wins
    n = g.interventions["two_commanders"]
    g.on_tick(0.0)  # the tick ends: a new instant
    assert g.filter(cmd(0.3), 0.1).vx == pytest.approx(0.3)
    assert g.interventions["two_commanders"] == n


def test_without_tick_marks_an_instant_is_one_clock_time():
    g = gate(**NO_ACCEL)
    g.filter(cmd(0.0), 0.0)
    assert g.filter(cmd(0.5), 0.0).is_zero()  # same time: the later may not loosen the stop
    assert g.filter(cmd(0.5), 0.1).vx == pytest.approx(0.5)  # a new time: a new instant


def test_command_timeout_sends_zero_once():
    g = gate(**NO_ACCEL)
    g.filter(cmd(0.5), 0.0)
    assert g.on_tick(0.3) is None
    zero = g.on_tick(0.5)
    assert zero is not None and zero.is_zero() and g.events[-1].kind == "timeout"
    assert g.on_tick(0.6) is None and g.interventions["timeout"] == 1


def test_events_and_counters_are_readable():
    g = gate(**NO_ACCEL)
    g.filter(cmd(math.nan), 0.0)
    g.filter(cmd(9.0), 0.1)
    assert set(g.interventions) == set(KINDS)
    assert g.intervention_count == sum(g.interventions.values()) == 2
    log = g.events[-1].as_log()
    assert log["kind"] == "gate" and log["rule"] == "speed" and log["after"] == [1.6, 0.0, 0.0]
    assert log["t"] == pytest.approx(0.1)


# -- the wrapper ---------------------------------------------------------------------------------
class FakeIO:
    def __init__(self, f: SensorFrame) -> None:
        self.frame = f
        self.sent: list[VelocityCommand] = []
        self.reads = 0

    def read(self) -> SensorFrame:
        self.reads += 1
        return self.frame

    def command(self, c: VelocityCommand) -> None:
        self.sent.append(c)


def test_gated_io_filters_reads_itself_when_blind_and_times_out():
    clock = ManualClock()
    backend = FakeIO(frame(0.0, tracks=[person(0.3, 0.0)]))
    io = gate_io(backend, {"safety": {"ax_max": 100.0}}, clock)
    assert isinstance(io, GatedIO) and io.gate.config.ax_max == 100.0
    io.command(cmd(1.0))  # the tree has read nothing: the gate reads a frame itself and sees the person
    assert backend.reads == 1 and backend.sent[-1].is_zero()
    backend.frame = frame(0.1, tracks=())
    clock.set(0.1)
    io.read()
    io.on_tick()
    io.command(cmd(1.0))
    assert backend.sent[-1].is_zero()  # the person seen at 0 s is remembered for memory_s (0.3 s)
    backend.frame = frame(0.5, tracks=())
    clock.set(0.5)
    io.read()
    io.on_tick()
    io.command(cmd(1.0))
    assert backend.sent[-1].vx == pytest.approx(1.0)
    clock.set(0.9)
    io.post_tick(None)
    assert not backend.sent[-1].is_zero()
    clock.set(1.0)
    io.post_tick(None)
    assert backend.sent[-1].is_zero() and io.gate.interventions["timeout"] == 1


# -- config --------------------------------------------------------------------------------------
def test_defaults_suit_the_scout_mini():
    c = safety_config({})
    assert (c.vx_max, c.vy_max, c.wz_max, c.command_timeout_s) == (1.6, 1.0, 1.5, 0.5)
    assert (c.person_radius_m, c.max_data_age_s, c.future_tolerance_s) == (0.6, 0.5, 0.05)  # 0.6 > contact 0.53


def test_config_errors_are_one_line_with_suggestions():
    with pytest.raises(ConfigError, match=r"^run config safety\.vx_mx: unknown key \(did you mean 'vx_max'\?\)"):
        safety_config({"safety": {"vx_mx": 1.0}})
    with pytest.raises(ConfigError, match=r"^run config safety\.vx_max: must be a number > 0, got -1$"):
        safety_config({"safety": {"vx_max": -1}})
    with pytest.raises(ConfigError, match=r"^run config safety\.vx_max: must be a number > 0, got a str"):
        gate_config_from({"vx_max": "fast"})
    with pytest.raises(ConfigError, match=r"^run config safety: must be a mapping"):
        safety_config({"safety": 3})
    with pytest.raises(ConfigError, match=r"point_max_z_m \(0.05\) must be > point_min_z_m"):
        safety_config({"safety": {"point_max_z_m": 0.05}})


def test_a_person_walking_away_closes_the_gap_slower_than_one_standing():
    ahead = [Track(id=1, t=0.0, x=0.9, y=0.0, vx=1.2, vy=0.0)]  # walking away at 1.2 m/s
    g = gate(frame(tracks=ahead), **NO_ACCEL)
    assert g.filter(cmd(1.0), 0.0).vx == pytest.approx(1.0)  # following a walker: not braked
    standing = gate(frame(tracks=[person(0.9, 0.0)]), **NO_ACCEL)
    assert standing.filter(cmd(1.0), 0.0).is_zero()  # the same gap to someone standing: braked


@pytest.mark.parametrize("limits", [dict(vx_max=6.0, vy_max=4.0), {}])
@pytest.mark.parametrize("seed", range(4))
def test_reading_only_the_still_points_that_can_matter_changes_no_command(seed, limits, monkeypatch):
    """The distance check reads the still points (scans, obstacles) near the robot only; the commands
    equal reading them all, as the robot drives away from where each was seen, at random speeds."""
    rng = np.random.default_rng(seed)
    scans = [np.column_stack([rng.uniform(-8, 8, 3000), rng.uniform(-8, 8, 3000), rng.uniform(-0.3, 1.0, 3000)])
             for _ in range(4)]

    def commands(crop: bool) -> list[VelocityCommand]:
        g = CommandGate(GateConfig(**limits, **NO_ACCEL))
        if not crop:  # the reference: every remembered point, whatever the reach asked for
            read = g._points
            monkeypatch.setattr(g, "_points", lambda now, *_: read(now))
        out = []
        for k in range(40):
            t = 0.05 * k
            x, y = 0.04 * k * math.cos(seed), 0.04 * k * math.sin(seed)
            g.observe(frame(t, x=x, y=y, yaw=0.1 * k, vx=rng_v[k, 0], vy=rng_v[k, 1], mode="lidar",
                            points=scans[(k // 2) % 4], points_t=t - t % 0.1,
                            obstacles=scans[(k + 1) % 4][::7, :2], tracks=[person(x + 0.8, y - 0.3, t)]))
            out.append(g.filter(cmd(*rng_c[k]), t))
        return out

    rng_v = rng.uniform(-3, 3, (40, 2))
    rng_c = rng.uniform(-5, 5, (40, 3))
    assert commands(True) == commands(False)
