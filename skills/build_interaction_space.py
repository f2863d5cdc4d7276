"""BuildInteractionSpace: the grid Q of candidate robot positions around the companion group."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import py_trees
from py_trees.ports import PortInformation

from bt_companion.model import Group, RobotState, Scene
from bt_companion.space import FRAMES, InteractionSpace, SpaceParams, build_space, group_heading
from bt_companion.tree.skill import Param, Skill

Status = py_trees.common.Status


class BuildInteractionSpace(Skill):
    """Build the interaction space (paper eq. 2-5) around the companion group, in its heading frame.

    The heading is low-pass filtered (time constant ``heading_tau_s``) so the grid does not
    twitch with every step of the members; while the group stands still the last heading
    is kept, and before the group has ever walked the global frame is used. Fails when no
    member of the group is visible (nothing to build a grid around).
    """

    INPUT_PORTS = {
        "group": PortInformation(data_type=Group, required=True, description="the companion group"),
        "tracks": PortInformation(data_type=tuple, required=True, description="tracked people (model.Track)"),
        "robot": PortInformation(data_type=RobotState, required=True, description="robot state in odom"),
        "obstacles": PortInformation(data_type=np.ndarray, required=False,
                                     description="(K, 2) obstacle points in odom"),
    }
    OUTPUT_PORTS = {
        "space": PortInformation(data_type=InteractionSpace, required=True,
                                 description="the grid with per-cell centre, distances and unsafe flags"),
    }
    PARAMETERS = {
        "frame": Param(str, default="heading", choices=FRAMES,
                       description="'heading' (x along the group's walk) or 'global' (the paper's exact form)"),
        "delta_m": Param(float, default=0.5, minimum=0.05, description="grid spacing Δ (paper: 0.5 m)"),
        "x_offset_m": Param(float, default=1.5, minimum=0.0, description="x offset of the grid (paper: 1.5 m)"),
        "y_offset_m": Param(float, default=1.5, minimum=0.0, description="y offset of the grid (paper: 1.5 m)"),
        "person_clearance_m": Param(float, default=1.0, minimum=0.0,
                                    description="cells closer than this to a person are unsafe (CBF r)"),
        "obstacle_clearance_m": Param(float, default=0.6, minimum=0.0,
                                      description="cells closer than this to an obstacle point are unsafe"),
        "still_speed_mps": Param(float, default=0.2, minimum=0.0,
                                 description="below this mean speed the group has no heading of its own"),
        "heading_tau_s": Param(float, default=0.5, minimum=0.0,
                               description="time constant of the heading filter (0: no filtering)"),
    }

    def __init__(self, name: str | None = None, **params: Any) -> None:
        super().__init__(name=name, **params)
        p = self.params
        self._space_params = SpaceParams(
            delta_m=p.delta_m, x_offset_m=p.x_offset_m, y_offset_m=p.y_offset_m, frame=p.frame,
            still_speed_mps=p.still_speed_mps, person_clearance_m=p.person_clearance_m,
            obstacle_clearance_m=p.obstacle_clearance_m,
        )
        self._heading: float | None = None
        self._heading_t: float | None = None

    def update(self) -> Status:
        group = self.read_input("group")
        tracks = self.read_input("tracks")
        robot = self.read_input("robot")
        if group is None or tracks is None or robot is None:
            self.feedback_message = "no group, tracks or robot yet"
            return Status.FAILURE
        obstacles = self.read_input("obstacles")
        obstacles = np.zeros((0, 2)) if obstacles is None else np.asarray(obstacles, dtype=float).reshape(-1, 2)
        scene = Scene(t=robot.t, robot=robot, tracks=tuple(tracks), obstacles=obstacles)
        if not any(tr.id in group.members for tr in scene.tracks):
            self.feedback_message = f"no member of {sorted(group.members)} is visible"
            return Status.FAILURE
        heading = self._filtered_heading(scene, group)
        space = build_space(scene, group, self._space_params, heading=heading)
        self._set_output("space", space)
        self.feedback_message = f"{space.n_rows}x{space.n_cols} grid ({space.frame} frame), " \
            f"{int((~space.unsafe).sum())} safe cells"
        return Status.SUCCESS

    def _filtered_heading(self, scene: Scene, group: Group) -> float | None:
        """Exponential filter on the unit circle; holds the last heading while the group stands."""
        raw = group_heading(scene, group.members, self._space_params.still_speed_mps)
        now = self.clock.now()
        if raw is None:
            return self._heading
        if self._heading is None or self._heading_t is None or self.params.heading_tau_s <= 0:
            self._heading = raw
        else:
            dt = max(0.0, now - self._heading_t)
            a = 1.0 - math.exp(-dt / self.params.heading_tau_s)
            err = math.atan2(math.sin(raw - self._heading), math.cos(raw - self._heading))
            self._heading = math.atan2(math.sin(self._heading + a * err), math.cos(self._heading + a * err))
        self._heading_t = now
        return self._heading


__all__ = ["BuildInteractionSpace"]
