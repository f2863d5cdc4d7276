"""GroupVisible: is enough of the companion group in view to keep walking with it?"""

from __future__ import annotations

import math

from py_trees.common import Status
from py_trees.ports import PortInformation

from bt_companion.model import Group, RobotState
from bt_companion.tree.skill import Param, Skill


class GroupVisible(Skill):
    """Succeed when at least min_members of the group are live tracks (within max_range_m); else fail.

    A belief about a group is only worth following while its members are actually seen:
    this is the condition that sends the companion tree to its Stop branch when the
    group is lost (everyone occluded, out of range, or the belief refers to dead tracks).
    """

    INPUT_PORTS = {
        "group": PortInformation(data_type=Group, required=True, description="the believed companion group"),
        "tracks": PortInformation(data_type=tuple, required=True, description="tracked people (model.Track)"),
        "robot": PortInformation(data_type=RobotState, required=False, description="robot state, for max_range_m"),
    }
    OUTPUT_PORTS = {
        "visible": PortInformation(data_type=int, required=False, description="how many members are in view"),
    }
    PARAMETERS = {
        "min_members": Param(int, default=1, minimum=1, description="members that must be in view"),
        "max_range_m": Param(float, default=None, nullable=True, minimum=0.0,
                             description="members farther than this from the robot do not count; null: any"),
    }

    def update(self) -> Status:
        group = self.read_input("group")
        tracks = self.read_input("tracks", default=())
        if group is None:
            self.feedback_message = "no group yet"
            return Status.FAILURE
        robot = self.read_input("robot")
        limit = self.params.max_range_m
        seen = 0
        for track in tracks:
            if track.id not in group.members:
                continue
            if limit is not None and robot is not None and math.hypot(track.x - robot.x, track.y - robot.y) > limit:
                continue
            seen += 1
        self._set_output("visible", seen)
        self.feedback_message = f"{seen}/{len(group)} members in view"
        return Status.SUCCESS if seen >= self.params.min_members else Status.FAILURE
