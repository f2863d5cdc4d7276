"""The command gate: the one path from a behaviour tree to the wheels.

Why it exists. Any skill may call ``context.io.command``; before the gate the last call of a
tick won, a tree file could ask for ``vx_max: 100`` or ``person_radius: 0.01``, and only the
simulated base clipped speeds, so what the sim showed was not what the ROS wire got (NaN and
1e9 went out as they came). The gate sits where Nav2 puts its velocity smoother and
collision monitor: after the tree, before ``RobotIO.command``, with limits from the robot's
run config (``safety:``), never from the tree. Every command passes these rules, in order:

1. ``non_finite``: a NaN or infinite component makes the whole command zero.
2. ``stale``: the data the tree decided on is too old (odometry or LiDAR older than
   ``max_data_age_s``), stamped in the future beyond ``future_tolerance_s`` (a frozen or
   mis-clocked source), or missing (no frame, or a LiDAR frame without a scan): zero.
3. ``speed``: each axis clamped to ``vx_min..vx_max``, ``+-vy_max``, ``+-wz_max``.
4. ``accel``: speeding up is limited to ``a_max * dt`` per axis from the previous command
   (open loop, as Nav2's velocity smoother); slowing down is never limited, so a brake is a
   brake.
5. ``proximity``: an independent last-stage distance check on the newest raw data -- LiDAR
   points (moved to odom with the scan's pose and the mount extrinsic, ground and overhead
   cut), obstacle points and tracks carried by the frame (a track whose estimate turned NaN is
   held on its last finite one, ``bt_companion.track_hold``). A point inside its stop radius
   (``point_radius_m``; ``person_radius_m`` for a track's centre) plus the braking distance
   at the current closing speed (plus, for a person walking toward the robot, how far they
   come while it brakes) makes the planar motion toward it removed: the robot may
   only slide past or move away, and stops when no such motion is left.
6. ``two_commanders``: several commands in one instant (one tick; without tick marks, one
   clock time) may only get more conservative: each axis keeps the smaller magnitude of the
   same sign (zero when the signs differ), so "last wins" can never loosen safety.
7. ``timeout``: no command for ``command_timeout_s`` makes the gate send zero itself
   (``on_tick`` after every tick, ``monitor`` on the front end's own schedule).

The collision monitor. A command stands until the next one, and a tick may be slow (a VLM
call parsed inline, a garbage-collector pause, a loaded CPU): the rules above would judge the
standing command only when the tree speaks again. ``monitor`` judges it again on every fresh
frame, on the front end's own schedule and independent of the tree -- the simulator at each
sensor sample, the ROS node on a timer in its sensor thread -- with ``stale`` (zero) and
``proximity`` (brake), as Nav2's collision monitor runs beside the controller. It only ever
makes the standing command more conservative and does not count as a command: the timeout
still runs from the tree's last one.

Every intervention is an event (time, kind, command before and after the rule, why) kept in
``events`` (the newest ``history``), counted per kind in ``interventions`` and in all in
``intervention_count``; ``GateEvent.as_log()`` is the decision log's ``kind: gate`` line.

Core: imports neither py_trees nor ROS.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from bt_companion.arrays import finite_rows_mask
from bt_companion.clock import Clock
from bt_companion.decisions import DecisionLog, NullDecisionLog
from bt_companion.errors import ConfigError, did_you_mean
from bt_companion.io import RobotIO, SensorFrame, sensor_pose_in_odom
from bt_companion.model import RobotState, VelocityCommand
from bt_companion.settings import check_settings, declared_settings, setting
from bt_companion.track_hold import FiniteTrackHold

#: The run-config section whose keys are the GateConfig fields.
SECTION = "safety"

#: Intervention kinds, in the order the rules run (``timeout`` comes from ``on_tick``).
KINDS = ("non_finite", "stale", "speed", "accel", "proximity", "two_commanders", "timeout")

_EPS = 1e-9


@dataclass(frozen=True)
class GateConfig:
    """The robot's safety limits (run config ``safety:``); defaults suit an AgileX Scout Mini-like base.

    The speed and acceleration defaults are ``control.motion.MotionLimits``'s; distances are
    robot centre to person centre or to a point, as the metrics measure them.
    """

    vx_max: float = setting(1.6, "forward speed limit (m/s)", above=0.0)
    vx_min: float = setting(-0.6, "reverse speed limit (m/s, <= 0)", maximum=0.0)
    vy_max: float = setting(1.0, "lateral speed limit (m/s)", above=0.0)
    wz_max: float = setting(1.5, "yaw rate limit (rad/s)", above=0.0)
    ax_max: float = setting(2.0, "forward acceleration limit (m/s^2)", above=0.0)
    ay_max: float = setting(2.0, "lateral acceleration limit (m/s^2)", above=0.0)
    aw_max: float = setting(3.0, "yaw acceleration limit (rad/s^2)", above=0.0)
    accel_step_max_s: float = setting(0.2, "longest gap between commands the acceleration limit credits (s)",
                                      above=0.0)
    command_timeout_s: float = setting(0.5, "no command for this long: send zero (s)", above=0.0)
    # robot and person touch at about 0.53 m centre to centre side-on (sim base half-width 0.3 m,
    # shoulders 0.23 m): the stop radius keeps a margin beyond contact
    person_radius_m: float = setting(0.6, "stop radius around a tracked person's centre (m); also the floor "
                                          "of a tree's person_radius", minimum=0.0)
    point_radius_m: float = setting(0.45, "stop radius around a LiDAR or obstacle point (m)", minimum=0.0)
    brake_decel_mps2: float = setting(1.5, "deceleration the base surely manages, for the braking distance "
                                           "added to the stop radius (m/s^2)", above=0.0)
    reaction_s: float = setting(0.1, "command-to-wheels latency plus one tick, for the braking distance (s)",
                                minimum=0.0)
    memory_s: float = setting(0.3, "what a frame showed stays in the distance check this long (s): the "
                                   "nearest of a few noisy readings is the safe one", minimum=0.0)
    point_min_z_m: float = setting(0.1, "LiDAR points lower than this (height above ground) are ground (m)")
    point_max_z_m: float = setting(2.0, "LiDAR points higher than this are overhead, not in the way (m)")
    max_data_age_s: float = setting(0.5, "odometry or a scan older than this is stale: zero (s)", above=0.0)
    future_tolerance_s: float = setting(0.05, "a stamp further in the future than this is stale: zero (s)",
                                        minimum=0.0)

    def __post_init__(self) -> None:
        check_settings(self)
        if self.point_max_z_m <= self.point_min_z_m:
            raise ValueError(f"GateConfig.point_max_z_m ({self.point_max_z_m:g}) must be > point_min_z_m "
                             f"({self.point_min_z_m:g})")


def gate_config_from(section: Any, where: str = "run config safety",
                     line: Callable[[str | None], int] | None = None) -> GateConfig:
    """The ``safety:`` section as a GateConfig; ConfigError in one line naming ``where`` and the key.

    ``line(key)`` (when given; ``key`` None: the section) is the line in the file, so ``where``
    may be the path and the message reads ``path:LINE: safety.key: ...``.
    """
    from bt_companion.reasoning.backends import check_value  # the shared one-value checker

    def at(key: str | None) -> str:
        if line is None:
            return where if key is None else f"{where}.{key}"
        return f"{where}:{line(key)}: {SECTION}" + ("" if key is None else f".{key}")

    if section is None:
        return GateConfig()
    if not isinstance(section, Mapping):
        raise ConfigError(f"{at(None)}: must be a mapping of {', '.join(declared_settings(GateConfig))}, "
                          f"got {type(section).__name__} {section!r}")
    declared = declared_settings(GateConfig)
    values: dict[str, Any] = {}
    for key, value in section.items():
        if key not in declared:
            raise ConfigError(f"{at(str(key))}: unknown key{did_you_mean(str(key), declared)}; "
                              f"keys: {', '.join(declared)}")
        try:
            values[str(key)] = check_value(declared[str(key)], value, "")
        except ConfigError as exc:
            raise ConfigError(f"{at(str(key))}: {str(exc).removeprefix(': ').removeprefix(str(key) + ' ')}") \
                from None
    try:
        return GateConfig(**values)
    except ValueError as exc:
        raise ConfigError(f"{at(None)}: {str(exc).replace('GateConfig.', '')}") from None


def safety_config(config: Mapping[str, Any] | None) -> GateConfig:
    """The GateConfig of a run config (a dict from ``config.load_run_config`` or built in code)."""
    return gate_config_from((config or {}).get(SECTION))


@dataclass(frozen=True)
class GateEvent:
    """One intervention: at ``t`` rule ``kind`` turned ``before`` into ``after``, because ``detail``."""

    t: float
    kind: str
    before: VelocityCommand
    after: VelocityCommand
    detail: str = ""

    def as_log(self) -> dict[str, Any]:
        """The decision log line (``kind: gate``; the rule is ``rule``)."""
        return {"t": round(self.t, 6), "kind": "gate", "rule": self.kind,
                "before": [self.before.vx, self.before.vy, self.before.wz],
                "after": [self.after.vx, self.after.vy, self.after.wz], "detail": self.detail}


def _finite(cmd: VelocityCommand) -> bool:
    return all(math.isfinite(v) for v in (cmd.vx, cmd.vy, cmd.wz))


def _same(a: VelocityCommand, b: VelocityCommand, eps: float = 1e-9) -> bool:
    return abs(a.vx - b.vx) <= eps and abs(a.vy - b.vy) <= eps and abs(a.wz - b.wz) <= eps


def _limit_speed_up(new: float, prev: float, step: float) -> float:
    """``new``, but no further from zero than ``step`` beyond ``prev`` (slowing down is free)."""
    if new * prev < 0.0:  # a reversal: braking to zero is free, speeding up the other way is not
        return max(-step, min(step, new))
    if abs(new) > abs(prev):
        return prev + max(-step, min(step, new - prev))
    return new


def _more_conservative(a: float, b: float) -> float:
    """Per axis: the smaller magnitude when both point the same way, else zero."""
    if a * b <= 0.0:
        return 0.0
    return a if abs(a) < abs(b) else b


class _Memory(NamedTuple):
    """What one frame showed, remembered for ``memory_s``: odom points, their stop radii and velocities."""

    t: float
    points: np.ndarray
    radii: np.ndarray
    vels: np.ndarray
    # Still points (a scan's, the obstacle layer's): where the robot was, each point's squared
    # distance from there, and the same for the points within ``near_m`` of there (the most
    # the check needs at the speed limits), so that it reads only those that can matter.
    still_from: tuple[np.ndarray, np.ndarray] | None = None
    near: tuple[float, np.ndarray, np.ndarray] | None = None  # near_m, points, squared distances


@dataclass(frozen=True)
class _Scene:
    """The frame the gate last saw and when it was read."""

    frame: SensorFrame
    read_at: float


MOVING_CMD = 0.05  # a command this fast (m/s, rad/s) must move the pose: the frozen-odometry check
PERSON_AWAY_CREDIT = 0.5  # share of a person's speed away from the robot counted in the braking distance
FROZEN_HOLD_S = 1.0  # stopped this long for a frozen pose before the robot may try again


class CommandGate:
    """The rules of the module docstring over a stream of frames (``observe``) and commands (``filter``)."""

    def __init__(self, config: GateConfig | None = None, history: int = 256) -> None:
        self.config = config or GateConfig()
        self.interventions: dict[str, int] = dict.fromkeys(KINDS, 0)
        self.events: deque[GateEvent] = deque(maxlen=history)
        self.intervention_count = 0
        self.commands = 0  # commands filtered
        self.last_sent = VelocityCommand.zero()
        self.last_sent_t: float | None = None
        self._scene: _Scene | None = None
        # frozen odometry: stamps keep coming but the pose never changes while the robot is told to move
        self._pose: tuple[float, float, float] | None = None
        self._pose_t = -math.inf
        self._moving_since: float | None = None
        self._frozen_pose: tuple[float, float, float] | None = None
        self._frozen_t = -math.inf
        self._scan_key: tuple[int, float | None] | None = None
        self._blocks_key: tuple[Any, ...] | None = None  # the last tracks and obstacles remembered, and when
        self._track_hold = FiniteTrackHold()  # a track whose estimate broke is still someone: held, not dropped
        # (read time, odom points (K, 2), stop radius of each) of the frames within memory_s
        # (t, points (K, 2) odom, stop radii (K,), velocities (K, 2): a person's, zero for points)
        self._memory: deque[_Memory] = deque(maxlen=64)
        # the command in force before the current instant (the acceleration limit's reference)
        self._base = VelocityCommand.zero()
        self._base_t: float | None = None
        self._ticks = 0  # on_tick calls: an instant is the time between two of them
        self._monitor_brake: tuple[float, VelocityCommand] | None = None  # (when, the command it braked)
        self._instant: tuple[int, float] | None = None

    # -- input -------------------------------------------------------------------------
    def observe(self, frame: SensorFrame, now: float | None = None) -> None:
        """Take a frame the tree read: its odometry, scan (moved to odom once per scan) and tracks.

        What a frame shows stays in the distance check for ``memory_s``: the nearest of a few
        noisy readings is the safe one, and a person who flickers out of one sample is still there.
        """
        cfg = self.config
        t = frame.t if now is None else now
        self._scene = _Scene(frame=frame, read_at=t)
        pose = (frame.robot.x, frame.robot.y, frame.robot.yaw)
        if pose != self._pose:
            self._pose, self._pose_t = pose, t
        if frame.points is not None:
            key = (id(frame.points), frame.points_t)
            if key != self._scan_key:
                self._scan_key = key
                self._remember_still(t, self._scan_to_odom(frame), frame.robot)
        instant = (t, frame.robot.t, frame.points_t, id(frame.obstacles) if frame.obstacles is not None else None,
                   tuple((tr.id, tr.x, tr.y, tr.vx, tr.vy) for tr in frame.tracks or ()))
        if instant == self._blocks_key:
            return  # the same data read again this instant (the tree and the monitor): remembered once
        self._blocks_key = instant
        if frame.obstacles is not None:
            obs = np.asarray(frame.obstacles, dtype=float)
            if obs.ndim == 2 and obs.shape[1] >= 2 and len(obs):
                self._remember_still(t, obs[:, :2][finite_rows_mask(obs, 2)], frame.robot)
        tracks = self._track_hold(frame.tracks, t) if frame.tracks else ()
        if tracks:
            rows = np.array([[tr.x, tr.y, tr.vx, tr.vy] for tr in tracks], dtype=float).reshape(-1, 4)
            self._memory.append(_Memory(t, rows[:, :2], np.full(len(rows), cfg.person_radius_m), rows[:, 2:]))
        while self._memory and self._memory[0].t < t - cfg.memory_s - _EPS:
            self._memory.popleft()

    def _remember_still(self, t: float, points: np.ndarray, robot: RobotState) -> None:
        cfg = self.config
        centre = np.array([robot.x, robot.y])
        dx, dy = points[:, 0] - centre[0], points[:, 1] - centre[1]
        d2 = dx * dx + dy * dy  # by columns: a row-wise sum of (N, 2) costs 10x
        v = math.hypot(cfg.vx_max, cfg.vy_max)  # the reach at the speed limits, for a robot that moves on
        near_m = cfg.point_radius_m + v * (cfg.reaction_s + cfg.memory_s) + v * v / (2 * cfg.brake_decel_mps2)
        close = d2 <= near_m * near_m
        self._memory.append(_Memory(t, points, np.full(len(points), cfg.point_radius_m), np.zeros((len(points), 2)),
                                    (centre, d2), (near_m, points[close], d2[close])))

    def _points(self, now: float, still_reach: float = math.inf,
                robot_xy: tuple[float, float] = (0.0, 0.0)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every point (odom, (K, 2)) seen within ``memory_s`` of ``now``, its stop radius and velocity.

        Of the still points only those within ``still_reach`` of ``robot_xy`` come back: each
        still entry knows its points' distances from where the robot was, and the robot has
        moved by at most the distance between the two places since (a triangle inequality).
        """
        recent = []
        for m in self._memory:
            if m.t < now - self.config.memory_s - _EPS or not len(m.points):
                continue
            if m.still_from is not None and m.near is not None and math.isfinite(still_reach):
                centre, d2 = m.still_from
                need = still_reach + math.dist(centre, robot_xy)
                near_m, near_pts, near_d2 = m.near
                pts = near_pts[near_d2 <= need * need] if need <= near_m else m.points[d2 <= need * need]
                recent.append((pts, m.radii[:len(pts)], m.vels[:len(pts)]))  # alike for all still points
            else:
                recent.append((m.points, m.radii, m.vels))
        if not recent:
            return np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2))
        return (np.vstack([p for p, _, _ in recent]), np.concatenate([r for _, r, _ in recent]),
                np.vstack([v for _, _, v in recent]))

    def _scan_to_odom(self, frame: SensorFrame) -> np.ndarray:
        """The scan's points in the height band, in odom (K, 2), float64.

        The band and the finiteness are judged on the cloud as stored (a float32 value and its
        float64 conversion are the same number, inf and NaN included), and only the kept rows'
        x and y are converted: most of a scan is ground, dropped here, and converting all of it
        cost more than the rest of the gate's work on a scan.
        """
        pts = np.asarray(frame.points)
        if pts.ndim != 2 or pts.shape[1] < 3 or not len(pts):
            return np.zeros((0, 2))
        if pts.dtype.kind != "f":
            pts = pts.astype(float)
        z = pts[:, 2].astype(float) + frame.extrinsic.z
        keep = finite_rows_mask(pts, 3) & (z >= self.config.point_min_z_m) & (z <= self.config.point_max_z_m)
        idx = np.flatnonzero(keep)
        px, py = pts[idx, 0].astype(float), pts[idx, 1].astype(float)
        sensor = sensor_pose_in_odom(frame.robot, frame.extrinsic)
        c, s = math.cos(sensor.yaw), math.sin(sensor.yaw)
        return np.column_stack([c * px - s * py + sensor.x, s * px + c * py + sensor.y])

    def frame_age(self, now: float) -> float:
        """Seconds since the gate last got a frame (inf: never)."""
        return math.inf if self._scene is None else now - self._scene.read_at

    # -- the rules ---------------------------------------------------------------------
    def filter(self, cmd: VelocityCommand, now: float) -> VelocityCommand:
        """The command to send for ``cmd`` at ``now``; every change is an event."""
        self.commands += 1
        instant = (self._ticks, now if self._ticks == 0 else 0.0)
        same_instant = instant == self._instant and self.last_sent_t is not None
        if not same_instant:
            self._instant = instant
            self._base, self._base_t = self._in_force(now), self.last_sent_t
            if self._monitor_brake is not None and abs(self._monitor_brake[0] - now) <= _EPS:
                # the monitor braked at this very instant: no time has passed for the base to slow
                # down, so the acceleration limit counts from what it was doing before the brake
                self._base = self._monitor_brake[1]
        out = cmd
        if not _finite(out):
            out = self._event(now, "non_finite", out, VelocityCommand.zero(), "a component is NaN or infinite")
        moving = max(abs(self.last_sent.vx), abs(self.last_sent.vy), abs(self.last_sent.wz)) > MOVING_CMD
        if not moving:
            self._moving_since = None
        elif self._moving_since is None:
            self._moving_since = now
        stale = self._staleness(now)
        if stale:
            out = self._event(now, "stale", out, VelocityCommand.zero(), stale)
        out = self._speed(now, out)
        out = self._accel(now, out)
        out = self._proximity(now, out)
        if same_instant:
            first = self.last_sent
            merged = VelocityCommand(_more_conservative(first.vx, out.vx), _more_conservative(first.vy, out.vy),
                                     _more_conservative(first.wz, out.wz))
            if not _same(merged, out):
                out = self._event(now, "two_commanders", out, merged,
                                  f"an earlier command this instant was ({first.vx:.2f}, {first.vy:.2f}, "
                                  f"{first.wz:.2f}); a later one may only be more conservative")
                out = self._proximity(now, out)
        self.last_sent, self.last_sent_t = out, now
        return out

    def monitor(self, now: float) -> VelocityCommand | None:
        """The collision monitor: the standing command judged on the newest frame; what to send (else None).

        Call ``observe`` with a fresh frame first. Only ``timeout``, ``stale`` and
        ``proximity`` run, the last only on a command at least ``reaction_s`` old (younger, it
        is still within the blind time its own check allowed for). A tree that commands at
        the instant the monitor braked is limited in acceleration from what the base was
        doing before the brake (no time has passed for it to slow down). A
        monitor may stop or brake the robot, never speed it up; the send time stays the
        tree's, so ``command_timeout_s`` still counts from the tree's last command; and it
        marks no instant (``on_tick`` does), so it may run between two commands of one tick
        without splitting them.
        """
        timed_out = self._timeout(now)
        if timed_out is not None:
            return timed_out
        standing = self._in_force(now)
        if standing.is_zero():
            return None
        stale = self._staleness(now)
        if stale:
            out = self._event(now, "stale", standing, VelocityCommand.zero(), f"monitor: {stale}")
        elif self.last_sent_t is not None and now - self.last_sent_t < self.config.reaction_s - _EPS:
            return None  # the command's own check covers this long (reaction_s is in its braking distance)
        else:
            out = self._proximity(now, standing, who="monitor: ")
        if _same(out, standing):
            return None
        self._monitor_brake = (now, standing)
        self.last_sent = out
        return out

    def on_tick(self, now: float) -> VelocityCommand | None:
        """End of an instant; the zero to send when the last command timed out (else None)."""
        self._ticks += 1
        return self._timeout(now)

    def _timeout(self, now: float) -> VelocityCommand | None:
        """The zero to send when the last command is ``command_timeout_s`` old (else None)."""
        if self.last_sent_t is None or self.last_sent.is_zero():
            return None
        age = now - self.last_sent_t
        if age < self.config.command_timeout_s:
            return None
        zero = self._event(now, "timeout", self.last_sent, VelocityCommand.zero(),
                           f"no command for {age:.2f} s (limit {self.config.command_timeout_s:g} s)")
        self.last_sent, self.last_sent_t = zero, now
        return zero

    def _in_force(self, now: float) -> VelocityCommand:
        """What the base is doing now, as far as the gate knows: the last command unless it timed out."""
        if self.last_sent_t is None or now - self.last_sent_t >= self.config.command_timeout_s:
            return VelocityCommand.zero()
        return self.last_sent

    def _staleness(self, now: float) -> str:
        """Why the data is stale (empty: fresh)."""
        cfg = self.config
        if self._scene is None:
            return "no sensor frame read yet"
        frame = self._scene.frame
        stamps = [("odometry", frame.robot.t)]
        if frame.mode in ("lidar", "ros") and frame.points is None:
            return "no LiDAR scan"
        if frame.points is not None:
            stamps.append(("scan", frame.points_t if frame.points_t is not None else -math.inf))
        for what, t in stamps:
            if not math.isfinite(t) or now - t > cfg.max_data_age_s:
                return f"{what} is {now - t:.2f} s old (limit {cfg.max_data_age_s:g} s)"
            if t - now > cfg.future_tolerance_s:
                return f"{what} is stamped {t - now:.2f} s in the future (tolerance {cfg.future_tolerance_s:g} s)"
        robot = frame.robot
        if not all(math.isfinite(v) for v in (robot.x, robot.y, robot.yaw, robot.vx, robot.vy, robot.wz)):
            return "odometry is not finite"
        return self._frozen(now)

    def _frozen(self, now: float) -> str:
        """The pose has not changed for ``max_data_age_s`` while the robot was told to move.

        Fresh stamps on a frozen pose (a stuck odometry driver, blocked wheels) look like good
        data; moving blind on them is what drives a robot into a person. Once seen, the gate
        stops the robot for ``FROZEN_HOLD_S``; then it may try again (at rest the pose cannot
        show whether odometry works), and is stopped again after ``max_data_age_s`` if the pose
        still does not move: while odometry stays frozen the robot only creeps.
        """
        if self._frozen_pose is not None:
            if self._pose == self._frozen_pose and now - self._frozen_t < FROZEN_HOLD_S:
                return "odometry frozen: the pose has not changed since the robot was stopped for it"
            # the pose moved (released), or the hold is over: a standing robot's pose cannot move
            # by itself, so it may try again, and is stopped again if the pose still does not move
            self._frozen_pose = None
            self._moving_since = None
            return ""
        if self._moving_since is None:
            return ""
        unchanged = now - max(self._pose_t, self._moving_since)
        if unchanged > self.config.max_data_age_s:
            self._frozen_pose, self._frozen_t = self._pose, now
            return (f"odometry frozen: the pose has not changed for {unchanged:.2f} s while the robot was "
                    f"commanded to move (limit {self.config.max_data_age_s:g} s)")
        return ""

    def _speed(self, now: float, cmd: VelocityCommand) -> VelocityCommand:
        cfg = self.config
        out = VelocityCommand(min(cfg.vx_max, max(cfg.vx_min, cmd.vx)), min(cfg.vy_max, max(-cfg.vy_max, cmd.vy)),
                              min(cfg.wz_max, max(-cfg.wz_max, cmd.wz)))
        if _same(out, cmd):
            return cmd
        return self._event(now, "speed", cmd, out, f"limits vx {cfg.vx_min:g}..{cfg.vx_max:g}, vy +-{cfg.vy_max:g}, "
                                                   f"wz +-{cfg.wz_max:g}")

    def _accel(self, now: float, cmd: VelocityCommand) -> VelocityCommand:
        cfg = self.config
        dt = cfg.accel_step_max_s if self._base_t is None else min(max(now - self._base_t, 0.0), cfg.accel_step_max_s)
        prev = self._base
        out = VelocityCommand(_limit_speed_up(cmd.vx, prev.vx, cfg.ax_max * dt),
                              _limit_speed_up(cmd.vy, prev.vy, cfg.ay_max * dt),
                              _limit_speed_up(cmd.wz, prev.wz, cfg.aw_max * dt))
        if _same(out, cmd, 1e-6):
            return cmd
        return self._event(now, "accel", cmd, out, f"speeding up from ({prev.vx:.2f}, {prev.vy:.2f}, {prev.wz:.2f}) "
                                                   f"over {dt:.3f} s")

    def _proximity(self, now: float, cmd: VelocityCommand, who: str = "") -> VelocityCommand:
        """Remove the planar motion toward anything inside its stop radius plus the braking distance."""
        scene = self._scene
        v = np.array([cmd.vx, cmd.vy])
        if scene is None or not v.any():
            return cmd
        cfg = self.config
        robot = scene.frame.robot
        fastest = max(float(np.hypot(*v)), math.hypot(robot.vx, robot.vy))  # the most any closing speed can be
        # a still point matters only within its radius plus the braking distance (the `near` test below)
        still_reach = cfg.point_radius_m + fastest * cfg.reaction_s + fastest ** 2 / (2 * cfg.brake_decel_mps2)
        points, all_radii, all_vels = self._points(now, still_reach + 1e-6, (robot.x, robot.y))
        if not len(points):
            return cmd
        c, s = math.cos(robot.yaw), math.sin(robot.yaw)
        d = points - np.array([robot.x, robot.y])
        rel = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])  # body frame
        dist = np.hypot(rel[:, 0], rel[:, 1])
        stop_s = cfg.reaction_s + fastest / cfg.brake_decel_mps2  # the longest the robot takes to stand
        walk = np.hypot(all_vels[:, 0], all_vels[:, 1])
        near = dist < all_radii + fastest * cfg.reaction_s + fastest ** 2 / (2 * cfg.brake_decel_mps2) + walk * stop_s
        if not near.any():
            return cmd
        rel, dist, radii = rel[near], dist[near], all_radii[near]
        u = rel / np.maximum(dist, 1e-9)[:, None]
        pv = all_vels[near]
        along = (c * pv[:, 0] + s * pv[:, 1]) * u[:, 0] + (-s * pv[:, 0] + c * pv[:, 1]) * u[:, 1]  # body frame
        # a person walking away closes the gap slower: credit at most half their speed away, so a
        # sudden stop of theirs is still covered by the braking distance
        away = np.maximum(0.0, along)
        closing = np.maximum(0.0, np.maximum(u @ v, u @ np.array([robot.vx, robot.vy])) - PERSON_AWAY_CREDIT * away)
        # a person walking toward the robot comes closer while it brakes: the robot must stand
        # before they arrive, or the contact is one it drove into
        toward = np.maximum(0.0, -along)
        zone = (radii + closing * cfg.reaction_s + closing ** 2 / (2 * cfg.brake_decel_mps2)
                + toward * (cfg.reaction_s + closing / cfg.brake_decel_mps2))
        inside = dist < zone
        if not inside.any():
            return cmd
        u, dist = u[inside], dist[inside]
        if not (u @ v > _EPS).any():
            return cmd
        for _ in range(16):  # project onto {v . u_i <= 0}: the most violated half-plane first
            dots = u @ v
            worst = int(np.argmax(dots))
            if dots[worst] <= _EPS:
                break
            v = v - dots[worst] * u[worst]
        if (u @ v > 1e-6).any():
            v = np.zeros(2)
        nearest = float(dist.min())
        out = VelocityCommand(float(v[0]), float(v[1]), cmd.wz)
        if _same(out, cmd):
            return cmd
        return self._event(now, "proximity", cmd, out,
                           f"{who}{int(inside.sum())} point(s) inside the stop zone, nearest {nearest:.2f} m: "
                           f"motion toward them removed")

    def _event(self, now: float, kind: str, before: VelocityCommand, after: VelocityCommand,
               detail: str) -> VelocityCommand:
        self.events.append(GateEvent(t=now, kind=kind, before=before, after=after, detail=detail))
        self.interventions[kind] += 1
        self.intervention_count += 1
        return after


class GatedIO:
    """A RobotIO that passes frames through the gate's eyes and commands through its rules.

    ``read()`` is the backend's, and the gate observes the frame; ``command()`` sends the
    gated command; ``on_tick()`` (or ``post_tick``, a ``Runtime.post_tick`` hook) ends a tick
    and applies the command timeout; ``monitor()`` is the collision monitor's pass, for a front
    end's own schedule (it applies the timeout too). When the tree has read no frame at this instant (a tree without
    ReadSensors, or one that commands before it reads), ``command()`` reads one itself, so the
    distance check never judges from an old picture.
    """

    def __init__(self, backend: RobotIO, gate: CommandGate, clock: Clock) -> None:
        self.backend = backend
        self.gate = gate
        self.clock = clock
        self.decisions: DecisionLog = NullDecisionLog()  # where every intervention is written
        self._logged = 0
        # the tree's thread commands while a front end's monitor may run in another (the ROS
        # node's sensor thread): one at a time through the gate
        self._lock = threading.RLock()

    def _log_new_events(self) -> None:
        """Write the gate's interventions since the last call to the decision log."""
        total = self.gate.intervention_count
        new, self._logged = total - self._logged, total
        for event in list(self.gate.events)[-new:] if new > 0 else ():
            entry = event.as_log()
            self.decisions.record(float(entry.pop("t")), str(entry.pop("kind")), **entry)

    @property
    def last_sent(self) -> VelocityCommand:
        """The command the backend was last given (what a controller should plan on from)."""
        return self.gate.last_sent

    def read(self) -> SensorFrame:
        with self._lock:
            frame = self.backend.read()
            self.gate.observe(frame, self.clock.now())
            return frame

    def command(self, cmd: VelocityCommand) -> None:
        with self._lock:
            now = self.clock.now()
            if self.gate.frame_age(now) > _EPS:  # the tree read nothing this instant: look for itself
                self.read()
            self.backend.command(self.gate.filter(cmd, now))
            self._log_new_events()

    def on_tick(self, now: float | None = None) -> None:
        """After every tick: the instant ends, and zero goes out when the command timed out."""
        with self._lock:
            zero = self.gate.on_tick(self.clock.now() if now is None else now)
            if zero is not None:
                self.backend.command(zero)
            self._log_new_events()

    def monitor(self, now: float | None = None) -> None:
        """The collision monitor's pass (see the module docstring): read a frame, brake if it shows danger.

        The front end calls it on its own schedule, with fresh data, whatever the tree is doing.
        """
        with self._lock:
            t = self.clock.now() if now is None else now
            self.gate.observe(self.backend.read(), t)
            braked = self.gate.monitor(t)
            if braked is not None:
                self.backend.command(braked)
            self._log_new_events()

    def post_tick(self, runtime: object) -> None:
        """``Runtime.post_tick`` hook: ``runtime.post_tick.append(gated.post_tick)``."""
        self.on_tick()

    def stop(self) -> None:
        """Send zero straight to the backend (shutdown); zero is always allowed."""
        with self._lock:
            zero = VelocityCommand.zero()
            self.gate.last_sent, self.gate.last_sent_t = zero, self.clock.now()
            self.backend.command(zero)


def gate_io(io: RobotIO, config: Mapping[str, Any] | None, clock: Clock, history: int = 256) -> GatedIO:
    """``io`` behind a command gate with the run config's ``safety:`` limits; what every front end calls."""
    return GatedIO(io, CommandGate(safety_config(config), history=history), clock)


__all__ = ["KINDS", "SECTION", "CommandGate", "GateConfig", "GateEvent", "GatedIO", "gate_config_from", "gate_io",
           "safety_config"]
