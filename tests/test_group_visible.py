"""GroupVisible: counts live members, optionally within range."""

from __future__ import annotations

import py_trees
from py_trees.common import Status

from bt_companion.model import Group, RobotState, Track
from bt_companion.skills.group_visible import GroupVisible
from bt_companion.tree import Context, ManualClock


def _node(**params) -> tuple[GroupVisible, py_trees.blackboard.Client]:
    node = GroupVisible(name="gv", **params)
    node.setup_ports(port_remappings={"group": "/group", "tracks": "/tracks", "robot": "/robot", "visible": "/vis"})
    node.setup(context=Context(io=None, clock=ManualClock()))
    client = py_trees.blackboard.Client(name="writer")
    for key in ("/group", "/tracks", "/robot"):
        client.register_key(key, access=py_trees.common.Access.WRITE)
    return node, client


def test_fails_without_group_and_counts_members():
    node, bb = _node(min_members=2)
    assert node.update() == Status.FAILURE
    bb.set("/group", Group(frozenset({1, 2, 3}), t=0.0))
    bb.set("/tracks", (Track(1, 0.0, 1.0, 0.0), Track(7, 0.0, 2.0, 0.0)))
    assert node.update() == Status.FAILURE and node.feedback_message == "1/3 members in view"
    bb.set("/tracks", (Track(1, 0.0, 1.0, 0.0), Track(2, 0.0, 2.0, 0.0)))
    assert node.update() == Status.SUCCESS
    assert py_trees.blackboard.Blackboard.get("/vis") == 2


def test_range_limit():
    node, bb = _node(min_members=1, max_range_m=5.0)
    bb.set("/group", Group(frozenset({1}), t=0.0))
    bb.set("/robot", RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0))
    bb.set("/tracks", (Track(1, 0.0, 6.0, 0.0),))
    assert node.update() == Status.FAILURE
    bb.set("/tracks", (Track(1, 0.0, 4.0, 0.0),))
    assert node.update() == Status.SUCCESS
