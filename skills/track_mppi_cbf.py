"""TrackWithMPPICBF: drive to the goal with MPPI, keep out of everyone's intimate zone with a CBF."""

from __future__ import annotations

import math

import numpy as np
import py_trees
from py_trees.ports import PortInformation

from bt_companion.control.costmap import CostmapConfig, LocalCostmap
from bt_companion.control.motion import MotionLimits
from bt_companion.control.mppi import MPPICBF, ControlResult, MPPIConfig
from bt_companion.model import Goal, RobotState, VelocityCommand
from bt_companion.tree.context import Context
from bt_companion.tree.skill import Param, Skill

Status = py_trees.common.Status


class TrackWithMPPICBF(Skill):
    """Track the goal with MPPI-CBF and send the shielded velocity command every tick.

    Everyone in ``tracks`` is protected by the CBF (group members and strangers alike:
    the intimate zone is everybody's), each predicted at constant velocity over the
    horizon; obstacles come in as odom points and become a local costmap around the robot.
    The skill stops the robot (zero command, FAILURE) when the goal or the robot state is
    missing or stale, when the goal is out of reach or inside an obstacle, and when no
    admissible command satisfies the CBF; ``stop_reason`` says which. Otherwise it keeps
    RUNNING (or SUCCESS on arrival, when ``arrival_tolerance_m`` is set), because following
    a group never finishes. Preempting it (INVALID) drops the warm start, so a later
    activation plans afresh from the measured velocity.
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
        "samples": Param(int, default=1000, minimum=2, maximum=65536, description="MPPI samples K"),
        "horizon": Param(int, default=30, minimum=1, maximum=500, description="MPPI horizon T (steps)"),
        "dt": Param(float, default=0.1, minimum=0.01, description="MPPI step (s); match the tick period"),
        "temperature": Param(float, default=5.0, minimum=1e-6, description="MPPI temperature lambda"),
        "w_x": Param(float, default=50.0, minimum=0.0, description="tracking weight along the goal's x"),
        "w_y": Param(float, default=10.0, minimum=0.0, description="tracking weight along the goal's y"),
        "w_yaw": Param(float, default=2.0, minimum=0.0, description="weight for facing the goal's yaw"),
        "w_o": Param(float, default=10000.0, minimum=0.0, description="obstacle cost where costmap >= tau"),
        "tau": Param(float, default=50.0, minimum=1.0, maximum=100.0, description="costmap threshold"),
        "w_cbf": Param(float, default=2000.0, minimum=0.0, description="weight of the CBF violation cost"),
        "cbf_gamma": Param(float, default=0.2, minimum=1e-3, maximum=1.0,
                           description="CBF decay rate: h(x+) >= (1 - gamma) h(x)"),
        "person_radius": Param(float, default=1.0, minimum=0.01, description="intimate-zone radius r (m)"),
        "tracking_frame": Param(str, default="goal", choices=("goal", "odom"),
                                description="frame of the w_x/w_y errors: the goal's yaw, or odom"),
        "robot_radius_m": Param(float, default=0.4, minimum=0.05, description="costmap inflation radius"),
        "costmap_size_m": Param(float, default=10.0, minimum=2.0, description="side of the local costmap"),
        "costmap_resolution_m": Param(float, default=0.1, minimum=0.01, description="costmap cell size"),
        "vx_max": Param(float, default=1.6, minimum=0.01, description="forward speed limit (m/s)"),
        "vx_min": Param(float, default=-0.6, maximum=0.0, description="reverse speed limit (m/s, <= 0)"),
        "vy_max": Param(float, default=1.0, minimum=0.01, description="lateral speed limit (m/s)"),
        "wz_max": Param(float, default=1.5, minimum=0.01, description="yaw rate limit (rad/s)"),
        "a_max": Param(float, default=2.0, minimum=0.01, description="linear acceleration limit (m/s^2)"),
        "aw_max": Param(float, default=3.0, minimum=0.01, description="yaw acceleration limit (rad/s^2)"),
        "goal_timeout_s": Param(float, default=2.0, minimum=0.0,
                                description="stop when the goal is older than this (0: never stale)"),
        "state_timeout_s": Param(float, default=0.5, minimum=0.0,
                                 description="stop when the robot state is older than this (0: never)"),
        "max_goal_distance_m": Param(float, default=12.0, minimum=0.1,
                                     description="a goal farther than this is out of reach: stop"),
        "arrival_tolerance_m": Param(float, default=0.0, minimum=0.0,
                                     description="SUCCESS within this distance when slow (0: keep RUNNING)"),
        "device": Param(str, default="", description="torch device: cpu, cuda, auto; '' = config control.device"),
        "seed": Param(int, default=0, description="noise seed; the same seed gives the same commands"),
        "threads": Param(int, default=1, minimum=0,
                         description="torch threads while planning (0: leave torch's setting); 1 avoids "
                                     "OpenMP stalls on a shared CPU"),
        "compile": Param(bool, default=False,
                         description="torch.compile the batch at setup (tens of seconds) for faster ticks"),
    }

    def on_setup(self, context: Context) -> None:
        if context.io is None:
            raise RuntimeError(f"{self.name}: the run context has no robot io")
        self._io = context.io
        p = self.params
        device = p.device or str((context.config.get("control") or {}).get("device", "cpu"))
        try:
            config = MPPIConfig(
                samples=p.samples, horizon=p.horizon, dt=p.dt, temperature=p.temperature,
                w_x=p.w_x, w_y=p.w_y, w_yaw=p.w_yaw, w_o=p.w_o, tau=p.tau, w_cbf=p.w_cbf,
                cbf_gamma=p.cbf_gamma, person_radius=p.person_radius, tracking_frame=p.tracking_frame,
                seed=p.seed, device=device, compile=p.compile, threads=p.threads or None,
            )
            limits = MotionLimits(vx_max=p.vx_max, vx_min=p.vx_min, vy_max=p.vy_max, wz_max=p.wz_max,
                                  ax_max=p.a_max, ay_max=p.a_max, aw_max=p.aw_max)
            self._costmap_config = CostmapConfig(
                size_m=p.costmap_size_m, resolution_m=p.costmap_resolution_m, robot_radius_m=p.robot_radius_m,
                inflation_radius_m=max(1.0, p.robot_radius_m + 0.3),
            )
        except ValueError as exc:
            raise RuntimeError(f"{self.name}: {exc}") from None
        self._controller = MPPICBF(config, limits)
        if p.compile:
            seconds = self._controller.warm_up()  # compile now, not on the first tick
            self.logger.info(f"{self.name}: compiled the MPPI batch in {seconds:.1f} s")
        self._costmap: LocalCostmap | None = None
        self._costmap_key: tuple | None = None
        self.last_result: ControlResult | None = None

    # -- tick ----------------------------------------------------------------------
    def update(self) -> Status:
        p = self.params
        goal = self._read("goal")
        robot = self._read("robot")
        if not isinstance(robot, RobotState):
            return self._stop("no robot state")
        if not isinstance(goal, Goal):
            return self._stop("no goal")
        now = self.clock.now()
        if p.state_timeout_s > 0 and now - robot.t > p.state_timeout_s:
            return self._stop(f"robot state is {now - robot.t:.2f} s old (limit {p.state_timeout_s} s)")
        if p.goal_timeout_s > 0 and now - goal.t > p.goal_timeout_s:
            return self._stop(f"goal is {now - goal.t:.2f} s old (limit {p.goal_timeout_s} s)")
        tracks = self._read("tracks") or ()
        try:
            costmap = self._local_costmap(robot, self._read("obstacles"))
            problem = self._controller.goal_problem(robot, goal, costmap, p.max_goal_distance_m)
            if problem is not None:
                return self._stop(problem)
            result = self._controller.command(robot, goal, tuple(tracks), costmap)
        except ValueError as exc:
            return self._stop(f"bad input: {exc}")
        self.last_result = result
        if not result.safe:
            return self._stop("no admissible command satisfies the CBF", shield_active=True)
        self._io.command(result.command)
        self._set_output("command", result.command)
        self._set_output("shield_active", result.shield_active)
        self._set_output("best_trajectory", result.trajectory)
        self._set_output("stop_reason", "")
        self.feedback_message = (
            f"cmd ({result.command.vx:.2f}, {result.command.vy:.2f}, {result.command.wz:.2f})"
            f"{' shielded' if result.shield_active else ''}"
        )
        if p.arrival_tolerance_m > 0:
            dist = math.hypot(goal.x - robot.x, goal.y - robot.y)
            if dist <= p.arrival_tolerance_m and math.hypot(robot.vx, robot.vy) < 0.1:
                return Status.SUCCESS
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID:
            # preempted: the warm start and the previous command no longer describe the robot
            self._controller.reset()

    # -- helpers -------------------------------------------------------------------
    def _read(self, port: str) -> object:
        """An input, or None when it is absent or None on the blackboard.

        py_trees 2.6 raises NotImplementedError for a key that holds None; for a controller
        that must stop rather than crash, "None" and "missing" mean the same thing.
        """
        try:
            return self.read_input(port)
        except NotImplementedError:
            return None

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
        self._controller.reset()
        self._set_output("command", command)
        self._set_output("shield_active", shield_active)
        self._set_output("best_trajectory", np.zeros((0, 3)))
        self._set_output("stop_reason", reason)
        self.feedback_message = f"stopped: {reason}"
        self.logger.debug(f"{self.name}: stopped: {reason}")
        return Status.FAILURE
