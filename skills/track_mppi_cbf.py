"""TrackWithMPPICBF: drive to the goal with MPPI, keep out of everyone's intimate zone with a CBF."""

from __future__ import annotations

import logging
import math
import re
from dataclasses import replace
from types import SimpleNamespace
from typing import Any

import numpy as np
import py_trees
from py_trees.ports import PortInformation

from bt_companion.config import control_device
from bt_companion.control.costmap import CostmapConfig, LocalCostmap, inflation_radius_for
from bt_companion.control.gate import GateConfig, safety_config
from bt_companion.control.motion import MotionLimits
from bt_companion.control.mppi import MPPICBF, ControlResult, MPPIConfig, resolve_device
from bt_companion.decisions import log_of
from bt_companion.errors import ConfigError
from bt_companion.model import Goal, RobotState, Track, VelocityCommand
from bt_companion.settings import declared_settings
from bt_companion.tree.context import Context
from bt_companion.tree.skill import Param, ParamError, Skill, config_from, params_from

Status = py_trees.common.Status
log = logging.getLogger(__name__)

# MPPIConfig fields exposed under their own names
_MPPI_FIELDS = ("samples", "horizon", "dt", "temperature", "w_x", "w_y", "w_yaw", "w_o", "tau", "w_cbf",
                "cbf_gamma", "person_radius", "shield", "tracking_frame")
# (config class, field) -> the skill parameter that sets it, where the names differ
_PARAM_OF = {
    ("MotionLimits", "ax_max"): "a_max", ("MotionLimits", "ay_max"): "a_max",
    ("CostmapConfig", "size_m"): "costmap_size_m", ("CostmapConfig", "resolution_m"): "costmap_resolution_m",
    ("CostmapConfig", "inflation_radius_m"): "robot_radius_m",  # derived: inflation_radius_for
}
_FIELD_RE = re.compile(r"\b(MPPIConfig|MotionLimits|CostmapConfig)\.(\w+)")


def _as_param_error(exc: ValueError) -> ParamError:
    """A core config's ValueError in the tree's terms: ``Cls.field`` becomes ``parameter 'name'``."""
    names: list[str] = []

    def sub(m: re.Match[str]) -> str:
        name = _PARAM_OF.get((m.group(1), m.group(2)), m.group(2))
        names.append(name)
        return f"parameter '{name}'"

    message = _FIELD_RE.sub(sub, str(exc))
    return ParamError(message, key=names[0] if names else None)


class TrackWithMPPICBF(Skill):
    """Track the goal with MPPI-CBF and send the shielded velocity command every tick.

    Everyone in ``tracks`` is protected by the CBF (group members and strangers alike:
    the intimate zone is everybody's), each predicted at constant velocity over the
    horizon; obstacles come in as odom points and become a local costmap around the robot.
    The skill stops the robot (zero command, FAILURE) when the goal or the robot state is
    missing or stale, when the goal is out of reach or inside an obstacle, and when no
    admissible command satisfies the CBF and braking is as good as anything else;
    ``stop_reason`` says which. When someone is already inside the radius and no command
    restores the condition in one step, but one moves away from them faster than braking
    (the shield's escape), that command is sent and the skill keeps RUNNING: standing still
    beside a slow person inside the zone only leaves both stuck there. Otherwise it keeps
    RUNNING (or SUCCESS on arrival, when ``arrival_tolerance_m`` is set), because following
    a group never finishes. Preempting it (INVALID) drops the warm start, so a later
    activation plans afresh from the measured velocity.

    ``w_cbf: 0`` with ``shield: false`` is the ablation without the CBF
    (``trees/companion_no_cbf.yaml``): MPPI's command goes out unprojected, and only the
    robot's command gate (run config ``safety:``), outside the tree, still guards it.
    """

    INPUT_PORTS = {
        "goal": PortInformation(data_type=Goal, required=True, description="where to drive (odom)"),
        "robot": PortInformation(data_type=RobotState, required=True, description="robot state in odom"),
        "tracks": PortInformation(data_type=tuple, required=False, default_value=(),
                                  description="tracked people (tuple of Track), all protected by the CBF"),
        "obstacles": PortInformation(data_type=np.ndarray, required=False,
                                     description="(K, 2) odom obstacle points for the local costmap"),
    }
    OUTPUT_PORTS = {
        "command": PortInformation(data_type=VelocityCommand, required=False, description="the command sent"),
        "shield_active": PortInformation(data_type=bool, required=False,
                                         description="the CBF shield changed MPPI's command this tick"),
        "best_trajectory": PortInformation(data_type=np.ndarray, required=False,
                                           description="(T+1, 3) planned x, y, yaw; empty when stopped"),
        "stop_reason": PortInformation(data_type=str, required=False,
                                       description="why the robot was stopped; empty while tracking"),
    }
    PARAMETERS = {
        # the controller's own settings: name, default, range and description from MPPIConfig,
        # MotionLimits and CostmapConfig (bt_companion.settings), so they exist once
        **params_from(MPPIConfig, only=_MPPI_FIELDS),
        **params_from(CostmapConfig, only=("robot_radius_m",)),
        **params_from(CostmapConfig, only=("size_m", "resolution_m"), prefix="costmap_"),
        **params_from(MotionLimits, only=("vx_max", "vx_min", "vy_max", "wz_max")),
        "a_max": Param.from_setting(declared_settings(MotionLimits)["ax_max"],
                                    description="linear acceleration limit (m/s^2), forward and lateral"),
        **params_from(MotionLimits, only=("aw_max",)),
        # the skill's own
        "goal_timeout_s": Param(float, default=2.0, minimum=0.0,
                                description="stop when the goal is older than this (0: never stale)"),
        "state_timeout_s": Param(float, default=0.5, minimum=0.0,
                                 description="stop when the robot state is older than this (0: never)"),
        "max_goal_distance_m": Param(float, default=12.0, minimum=0.1,
                                     description="a goal farther than this is out of reach: stop"),
        "arrival_tolerance_m": Param(float, default=0.0, minimum=0.0,
                                     description="SUCCESS within this distance when slow (0: keep RUNNING)"),
        # MPPIConfig fields whose tree form means more: '' = the run config's device, 0 threads = None
        "device": Param(str, default="", description="torch device: cpu, cuda, auto; '' = config control.device"),
        **params_from(MPPIConfig, only=("seed",)),
        "threads": Param(int, default=1, minimum=0,
                         description="torch threads while planning (0: leave torch's setting); 1 avoids "
                                     "OpenMP stalls on a shared CPU"),
        **params_from(MPPIConfig, only=("compile",),
                      overrides={"compile": {"description": "torch.compile the batch at setup (tens of "
                                                            "seconds) for faster ticks"}}),
    }

    def __init__(self, name: str | None = None, **params: Any) -> None:
        super().__init__(name=name, **params)  # validate_params has built the core configs once already
        self._config, self._limits, self._costmap_config = self._core_configs(self.params)
        self._controller: MPPICBF | None = None
        self._costmap: LocalCostmap | None = None
        self._costmap_key: tuple | None = None
        self.last_result: ControlResult | None = None
        self.safety_adjustments: tuple[str, ...] = ()  # what the robot's safety floor changed (on_setup)

    @classmethod
    def validate_params(cls, given: dict[str, Any]) -> dict[str, Any]:
        """The declared checks, then the core configs' own (cross-field, device): all at load time."""
        values = super().validate_params(given)
        cls._core_configs(SimpleNamespace(**values))
        return values

    @staticmethod
    def _core_configs(p: Any) -> tuple[MPPIConfig, MotionLimits, CostmapConfig]:
        """The controller's configs from the params; a ParamError names the parameter at fault.

        An explicit ``device`` is resolved here (CUDA asked for but absent is a load error);
        an empty one stands for the run config's ``control.device``, resolved in on_setup.
        """
        if p.device:
            try:
                resolve_device(p.device)
            except ValueError as exc:
                raise ParamError(f"parameter 'device': {exc}", key="device") from None
        try:
            # config_from takes every declared field the params hold under its name (or prefix + name)
            config = config_from(MPPIConfig, p, device=p.device or "cpu", threads=p.threads or None)
            limits = config_from(MotionLimits, p, ax_max=p.a_max, ay_max=p.a_max)
            costmap = config_from(CostmapConfig, p, prefix="costmap_", robot_radius_m=p.robot_radius_m,
                                  inflation_radius_m=inflation_radius_for(p.robot_radius_m))
        except ValueError as exc:
            raise _as_param_error(exc) from None
        return config, limits, costmap

    def on_setup(self, context: Context) -> None:
        if context.io is None:
            raise RuntimeError(f"{self.name}: the run context has no robot io")
        self._io = context.io
        self._decisions = log_of(context.services)
        self._last_stop: str | None = None
        config = self._config
        if not self.params.device:
            name = control_device(context.config)
            try:
                resolve_device(name)
            except ValueError as exc:
                raise ConfigError(f"{self.name}: run config control.device: {exc}") from None
            config = replace(config, device=name)
        config, limits = self._with_safety_floor(config, self._limits, safety_config(context.config))
        self._controller = MPPICBF(config, limits)
        if config.compile:
            seconds = self._controller.warm_up()  # compile now, not on the first tick
            log.info(f"{self.name}: compiled the MPPI batch in {seconds:.1f} s")
        self._costmap = None
        self._costmap_key = None
        self.last_result = None

    def _with_safety_floor(self, config: MPPIConfig, limits: MotionLimits,
                           floor: GateConfig) -> tuple[MPPIConfig, MotionLimits]:
        """The tree's radius and limits, never less safe than the robot's (run config ``safety:``).

        A tree may tighten safety (a larger ``person_radius``, lower speeds), never loosen it:
        radius = max(tree, floor), limits = min(tree, floor); logged once when the tree asked
        for less. The command gate enforces the same limits on whatever is sent.
        """
        radius = max(config.person_radius, floor.person_radius_m)
        tightened: dict[str, Any] = {
            "vx_max": min(limits.vx_max, floor.vx_max), "vx_min": max(limits.vx_min, floor.vx_min),
            "vy_max": min(limits.vy_max, floor.vy_max), "wz_max": min(limits.wz_max, floor.wz_max),
            "ax_max": min(limits.ax_max, floor.ax_max), "ay_max": min(limits.ay_max, floor.ay_max),
            "aw_max": min(limits.aw_max, floor.aw_max),
        }
        loosened = [f"{_PARAM_OF.get(('MotionLimits', k), k)}={getattr(limits, k):g} -> {v:g}"
                    for k, v in tightened.items() if v != getattr(limits, k)]
        if radius != config.person_radius:
            loosened.insert(0, f"person_radius={config.person_radius:g} -> {radius:g}")
        if loosened:
            log.warning(f"{self.name}: the tree asked for less safety than the robot's floor "
                                f"(run config safety:); using {', '.join(dict.fromkeys(loosened))}")
        self.safety_adjustments = tuple(dict.fromkeys(loosened))
        return replace(config, person_radius=radius), replace(limits, **tightened)

    @property
    def controller(self) -> MPPICBF:
        if self._controller is None:
            raise RuntimeError(f"{self.name}: used before setup(context=...)")
        return self._controller

    # -- tick ----------------------------------------------------------------------
    def update(self) -> Status:
        p = self.params
        goal = self.read_input("goal")
        robot = self.read_input("robot")
        if not isinstance(robot, RobotState):
            return self._stop("no robot state")
        if not isinstance(goal, Goal):
            return self._stop("no goal")
        now = self.clock.now()
        if p.state_timeout_s > 0 and now - robot.t > p.state_timeout_s:
            return self._stop(f"robot state is {now - robot.t:.2f} s old (limit {p.state_timeout_s} s)")
        if p.goal_timeout_s > 0 and now - goal.t > p.goal_timeout_s:
            return self._stop(f"goal is {now - goal.t:.2f} s old (limit {p.goal_timeout_s} s)")
        tracks = self._read_tracks()
        try:
            costmap = self._local_costmap(robot, self.read_input("obstacles"))
            problem = self.controller.goal_problem(robot, goal, costmap, p.max_goal_distance_m)
            if problem is not None:
                return self._stop(problem)
            result = self.controller.command(robot, goal, tracks, costmap)
        except ValueError as exc:
            return self._stop(f"bad input: {exc}")
        self.last_result = result
        if not result.safe and not result.escape:
            return self._stop("no admissible command satisfies the CBF", shield_active=True)
        self._io.command(result.command)
        sent = getattr(self._io, "last_sent", None)  # behind a command gate: what really went out
        if isinstance(sent, VelocityCommand) and sent != result.command:
            self.controller.sent(sent)
        self._set_output("command", result.command)
        self._set_output("shield_active", result.shield_active)
        self._set_output("best_trajectory", result.trajectory)
        self._set_output("stop_reason", "")
        self._last_stop = None
        self.feedback_message = (
            f"cmd ({result.command.vx:.2f}, {result.command.vy:.2f}, {result.command.wz:.2f})"
            f"{' shielded' if result.shield_active else ''}{' escaping (CBF infeasible)' if result.escape else ''}"
        )
        if p.arrival_tolerance_m > 0:
            dist = math.hypot(goal.x - robot.x, goal.y - robot.y)
            if dist <= p.arrival_tolerance_m and math.hypot(robot.vx, robot.vy) < 0.1:
                return Status.SUCCESS
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID and self._controller is not None:
            # preempted: the warm start and the previous command no longer describe the robot
            self._controller.reset()

    # -- helpers -------------------------------------------------------------------

    def _read_tracks(self) -> tuple[Track, ...]:
        """The tracks input as a tuple (none: nobody to protect)."""
        tracks = self.read_input("tracks")
        return tuple(tracks) if isinstance(tracks, (tuple, list)) else ()

    def _local_costmap(self, robot: RobotState, obstacles: object) -> LocalCostmap | None:
        """Rebuild the costmap when the points change or the robot nears the map's edge."""
        if obstacles is None:
            return None
        pts = np.asarray(obstacles, dtype=float)
        if pts.size == 0:
            return None
        if pts.ndim != 2 or pts.shape[1] < 2:
            raise ValueError(f"obstacles must be an (K, 2) array, got shape {pts.shape}")
        cm, key = self._costmap, self._costmap_key
        quarter = self._costmap_config.size_m / 4
        if (
            cm is not None and key is not None
            and abs(robot.x - key[1]) < quarter and abs(robot.y - key[2]) < quarter
            and (key[0] is obstacles or (key[0].shape == pts.shape and np.array_equal(key[0], pts)))
        ):
            return cm
        self._costmap = LocalCostmap.from_points(pts, (robot.x, robot.y), self._costmap_config)
        self._costmap_key = (pts.copy(), robot.x, robot.y)
        return self._costmap

    def _stop(self, reason: str, shield_active: bool = False) -> Status:
        command = VelocityCommand.zero()
        self._io.command(command)
        self.controller.reset()
        self._set_output("command", command)
        self._set_output("shield_active", shield_active)
        self._set_output("best_trajectory", np.zeros((0, 3)))
        self._set_output("stop_reason", reason)
        self.feedback_message = f"stopped: {reason}"
        self.logger.debug(f"{self.name}: stopped: {reason}")
        kind = reason.split(":")[0].split(" (")[0]  # one line a reason, not one a tick while it stands
        if kind != self._last_stop:
            self._decisions.record(self.clock.now(), "stop", skill=self.name, reason=reason)
            self._last_stop = kind
        return Status.FAILURE
