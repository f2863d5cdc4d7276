"""BuildInteractionSpace: the grid Q of candidate robot positions around the companion group."""

from __future__ import annotations

from typing import Any

import numpy as np
import py_trees
from py_trees.ports import PortInformation

from bt_companion.model import Group, RobotState, Scene
from bt_companion.space import HeadingFilter, InteractionSpace, SpaceParams, build_space, group_heading
from bt_companion.tree.skill import Param, Skill, config_from, params_from

Status = py_trees.common.Status

_EXPOSED = ("frame", "delta_m", "x_offset_m", "y_offset_m", "person_clearance_m", "obstacle_clearance_m",
            "still_speed_mps")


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
        **params_from(SpaceParams, only=_EXPOSED),
        "heading_tau_s": Param(float, default=0.5, minimum=0.0,
                               description="time constant of the heading filter (0: no filtering)"),
    }

    def __init__(self, name: str | None = None, **params: Any) -> None:
        super().__init__(name=name, **params)
        self._space_params = config_from(SpaceParams, self.params)
        self._heading = HeadingFilter(self.params.heading_tau_s)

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
        raw = group_heading(scene, group.members, self._space_params.still_speed_mps)
        return self._heading.update(raw, self.clock.now())


__all__ = ["BuildInteractionSpace"]
