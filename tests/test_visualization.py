"""What RViz is shown: the companion tree ticked in the sim, its beliefs as markers, picture and JSON.

One episode (s2, the pillar and the passage, oracle perception) runs the shipped companion
tree for 8 s of sim time; then the sensors freeze (the same frame read over and over) until
the tree stops for stale data. The messages are taken at both moments and checked against
the blackboard: one marker per track at the track, the members' hull, every cell of the grid
with the chosen one highlighted, MPPI's whole plan, a circle at the CBF radius around each
person, and, once stopped, nothing left over. Each message must also survive CDR.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import py_trees
import pytest
from scipy.spatial import ConvexHull

from bt_companion.model import Cell, Group, Track
from bt_companion.reasoning import render
from bt_companion.ros import visualization as viz
from bt_companion.ros.beliefs import Beliefs, source_kind
from bt_companion.ros.markers import (
    BLOCKED,
    CHOSEN,
    CIRCLE_SEGMENTS,
    FREE,
    NS_CBF,
    NS_CELL_LABEL,
    NS_GROUP,
    NS_PATH,
    NS_SPACE,
    NS_TRACK_IDS,
    NS_TRACKS,
    OTHER_PERSON,
    UNSAFE,
    convex_hull,
    marker_array,
)
from bt_companion.ros.typestore import deserialize, serialize
from bt_companion.sim.runner import SimTruth
from bt_companion.sim.scenario import load_scenario
from bt_companion.sim.sim_io import SimClock, SimIO
from bt_companion.sim.simulation import SimConfig, Simulation
from bt_companion.space import InteractionSpace
from bt_companion.tree import Context, Runtime, load_tree

RATE_HZ = 10.0


class _FreezableIO:
    """The sim's IO, until ``freeze()``: then the last frame is read again and again (a dead driver)."""

    def __init__(self, sim: Simulation) -> None:
        self.io = SimIO(sim)
        self.frozen: Any = None
        self.last: Any = None

    def read(self) -> Any:
        if self.frozen is not None:
            return self.frozen
        self.last = self.io.read()
        return self.last

    def command(self, cmd: Any) -> None:
        self.io.command(cmd)

    def freeze(self) -> None:
        self.frozen = self.last


@dataclass
class Moment:
    """What the tree held at one instant, and the visuals built from it."""

    t: float
    values: dict[str, Any]
    messages: dict[str, tuple[str, Any]]
    horizon: int
    radius: float
    built: dict[str, int]


def _companion_in_sim() -> tuple[Runtime, SimClock, Simulation, _FreezableIO]:
    py_trees.blackboard.Blackboard.clear()
    sim = Simulation(load_scenario("s2_obstacles"), 0, SimConfig(perception="oracle"))
    clock = SimClock(sim)
    io = _FreezableIO(sim)
    runtime = Runtime(tree=load_tree("companion"), context=Context(io=io, clock=clock, truth=SimTruth(sim)),
                      rate_hz=RATE_HZ)
    runtime.setup()
    return runtime, clock, sim, io


def _tick(runtime: Runtime, clock: SimClock, seconds: float) -> None:
    for _ in range(round(seconds * RATE_HZ)):
        runtime.tick_once()
        clock.sleep_until(clock.now() + 1.0 / RATE_HZ)


def _capture(runtime: Runtime, visuals: viz.TreeVisuals, t: float) -> Moment:
    keys = {"tracks": "/tracks", "group": "/group", "space": "/space", "cell": "/cell", "path": "/best_trajectory",
            "robot": "/robot", "cell_source": "/cell_source", "goal": "/goal"}
    controller = next(n for n in runtime.root.iterate() if type(n).__name__ == "TrackWithMPPICBF").controller
    msgs = {topic: (type_name, msg) for topic, type_name, msg in visuals.messages(t, viz.TOPICS)}
    values = {name: runtime.blackboard_get(key) for name, key in keys.items()}
    values["picture"] = visuals.render_picture(visuals.beliefs(t))
    return Moment(t=t, values=values, messages=msgs, horizon=controller.config.horizon,
                  radius=controller.config.person_radius, built=dict(visuals.built))


@pytest.fixture(scope="module")
def moments() -> tuple[Moment, Moment]:
    runtime, clock, sim, io = _companion_in_sim()
    try:
        visuals = viz.TreeVisuals(runtime)
        _tick(runtime, clock, 8.0)
        # the post-tick moment: the statuses and the blackboard of the last tick
        accompanying = _capture(runtime, visuals, clock.now())
        io.freeze()
        _tick(runtime, clock, 1.5)
        stopped = _capture(runtime, visuals, clock.now())
    finally:
        runtime.shutdown()
        sim.close()
    return accompanying, stopped


def _markers(moment: Moment, ns: str) -> list[Any]:
    return [m for m in moment.messages["markers"][1].markers if m.ns == ns]


def test_the_scene_is_what_the_checks_need(moments):
    now, _ = moments
    assert isinstance(now.values["group"], Group) and len(now.values["group"].members) == 3
    assert isinstance(now.values["space"], InteractionSpace) and now.values["space"].blocked.any()  # the pillar
    assert isinstance(now.values["cell"], Cell)
    assert len(now.values["tracks"]) >= 4  # the three members and the passer-by


def test_markers_start_with_deleteall_and_share_frame_and_stamp(moments):
    now, _ = moments
    type_name, array = now.messages["markers"]
    assert type_name == "visualization_msgs/msg/MarkerArray"
    first = array.markers[0]
    assert first.action == first.DELETEALL and first.ns == ""
    assert {m.header.frame_id for m in array.markers} == {"odom"}
    stamp = array.markers[1].header.stamp
    assert stamp.sec + stamp.nanosec * 1e-9 == pytest.approx(now.t, abs=1e-6)
    assert all(m.lifetime.sec == 1 and m.lifetime.nanosec == 0 for m in array.markers[1:])
    ids = [(m.ns, m.id) for m in array.markers[1:]]
    assert len(ids) == len(set(ids))  # a marker a (namespace, id): none replaces another


def test_one_cylinder_and_one_label_per_track_at_the_track(moments):
    now, _ = moments
    tracks = {tr.id: tr for tr in now.values["tracks"]}
    bodies = _markers(now, NS_TRACKS)
    labels = _markers(now, NS_TRACK_IDS)
    assert sorted(m.id for m in bodies) == sorted(tracks) == sorted(m.id for m in labels)
    for m in bodies:
        assert m.type == m.CYLINDER
        assert (m.pose.position.x, m.pose.position.y) == pytest.approx((tracks[m.id].x, tracks[m.id].y))
    for m in labels:
        assert m.type == m.TEXT_VIEW_FACING and m.text == str(m.id)
        assert (m.pose.position.x, m.pose.position.y) == pytest.approx((tracks[m.id].x, tracks[m.id].y))
    members = now.values["group"].members
    grey = {m.id for m in bodies if (m.color.r, m.color.g, m.color.b) == OTHER_PERSON[:3]}
    assert grey == set(tracks) - members  # members in their picture colour, everyone else grey


def test_the_group_hull_is_the_members_convex_hull(moments):
    now, _ = moments
    members = [tr for tr in now.values["tracks"] if tr.id in now.values["group"].members]
    xy = np.array([[tr.x, tr.y] for tr in members])
    expected = {tuple(np.round(xy[i], 6)) for i in ConvexHull(xy).vertices}
    hull = next(m for m in _markers(now, NS_GROUP) if m.type == m.LINE_STRIP)
    pts = [(p.x, p.y) for p in hull.points]
    assert pts[0] == pts[-1]  # closed
    assert {tuple(np.round(p, 6)) for p in pts[:-1]} == expected and len(pts) - 1 == len(expected)
    label = next(m for m in _markers(now, NS_GROUP) if m.type == m.TEXT_VIEW_FACING)
    assert label.text == "group " + ", ".join(str(i) for i in sorted(now.values["group"].members))


def test_the_grid_has_every_cell_in_place_and_the_chosen_one_highlighted(moments):
    now, _ = moments
    space, cell = now.values["space"], now.values["cell"]
    (grid,) = _markers(now, NS_SPACE)
    assert grid.type == grid.CUBE_LIST
    assert len(grid.points) == len(grid.colors) == space.n_rows * space.n_cols
    yaw = 2 * math.atan2(grid.pose.orientation.z, grid.pose.orientation.w)
    c, s = math.cos(yaw), math.sin(yaw)
    odom = np.array([[grid.pose.position.x + c * p.x - s * p.y, grid.pose.position.y + s * p.x + c * p.y]
                     for p in grid.points])
    np.testing.assert_allclose(odom, space.centres.reshape(-1, 2), atol=1e-9)
    colours = np.array([[k.r, k.g, k.b, k.a] for k in grid.colors]).reshape(space.n_rows, space.n_cols, 4)
    np.testing.assert_allclose(colours[cell.row - 1, cell.col - 1], CHOSEN)
    is_colour = lambda rgba: np.all(np.isclose(colours, rgba), axis=-1)  # noqa: E731
    assert is_colour(CHOSEN).sum() == 1
    others = np.ones(space.unsafe.shape, bool)
    others[cell.row - 1, cell.col - 1] = False
    assert np.array_equal(is_colour(BLOCKED), space.blocked & others)
    assert np.array_equal(is_colour(UNSAFE), space.unsafe & ~space.blocked & others)
    assert np.array_equal(is_colour(FREE), ~space.unsafe & others)
    (label,) = _markers(now, NS_CELL_LABEL)
    assert label.text == f"cell ({cell.row}, {cell.col}) geometric"  # the offline reasoner chose it


def test_the_mppi_path_is_the_whole_plan(moments):
    now, _ = moments
    (path,) = _markers(now, NS_PATH)
    assert path.type == path.LINE_STRIP
    assert len(path.points) == now.horizon + 1
    np.testing.assert_allclose([(p.x, p.y) for p in path.points], now.values["path"][:, :2])


def test_a_cbf_circle_at_the_controllers_radius_around_every_person(moments):
    now, _ = moments
    tracks = {tr.id: tr for tr in now.values["tracks"]}
    circles = _markers(now, NS_CBF)
    assert sorted(m.id for m in circles) == sorted(tracks)
    assert now.radius == pytest.approx(1.0)
    for m in circles:
        pts = np.array([(p.x, p.y) for p in m.points])
        assert len(pts) == CIRCLE_SEGMENTS + 1 and np.allclose(pts[0], pts[-1])
        np.testing.assert_allclose(np.hypot(*(pts - [tracks[m.id].x, tracks[m.id].y]).T), now.radius)


def test_the_reasoner_picture_is_the_interaction_space_picture(moments):
    now, _ = moments
    type_name, image = now.messages["reasoner_image"]
    assert type_name == "sensor_msgs/msg/Image" and image.encoding == "bgr8" and image.step == 3 * image.width
    img = np.asarray(image.data, dtype=np.uint8).reshape(image.height, image.width, 3)
    space, cell = now.values["space"], now.values["cell"]
    layout = render.SpaceLayout.of(space.n_cols, space.n_rows)
    assert img.shape == now.values["picture"].shape and image.width == layout.width
    assert (img != 255).any(axis=-1).mean() > 0.1  # not blank: grid, people, labels
    x0, y0, x1, y1 = layout.cell_box(cell.row, cell.col)  # the chosen cell is outlined green, as 'previous'
    box = img[y0:y1 + 1, x0:x1 + 1].reshape(-1, 3)
    assert (box == render.PREVIOUS).all(axis=1).sum() > 20
    unsafe_row, unsafe_col = (int(i) + 1 for i in np.argwhere(space.unsafe)[0])
    ux0, uy0, ux1, uy1 = layout.cell_box(unsafe_row, unsafe_col)  # unsafe cells filled light red
    assert (img[uy0:uy1, ux0:ux1].reshape(-1, 3) == render.UNSAFE_FILL).all(axis=1).sum() > 20


def test_group_and_cell_json(moments):
    now, _ = moments
    group = json.loads(now.messages["group"][1].data)
    assert group["ids"] == sorted(now.values["group"].members) and group["in_force"] is True
    assert group["source"] == "geometric" and group["source_detail"] == "vlm:geometric"
    assert group["age_s"] == pytest.approx(now.t - now.values["group"].t, abs=1e-3) and group["age_s"] >= 0
    assert set(group["xy"]) == {str(i) for i in group["ids"]}
    cell = json.loads(now.messages["cell"][1].data)
    c = now.values["cell"]
    assert (cell["row"], cell["col"]) == (c.row, c.col)
    assert (cell["x"], cell["y"]) == pytest.approx((c.x, c.y), abs=1e-3)
    assert cell["source"] == "geometric" and cell["safe"] is True and cell["ids"] == group["ids"]
    assert cell["grid"] == [now.values["space"].n_rows, now.values["space"].n_cols]
    assert cell["age_s"] == pytest.approx(now.t - now.values["goal"].t, abs=1e-3)
    status = json.loads(now.messages["tree_status"][1].data)
    assert status["format"] == "bt_companion.tree_status/1" and status["tree"] == "Companion"
    assert status["root"]["name"] == "CompanionOrStop" and status["status"] == "RUNNING"
    assert status["blackboard"]["/group"]["members"] == group["ids"]


def test_every_message_survives_cdr(moments):
    for moment in moments:
        for topic, (type_name, msg) in moment.messages.items():
            data = serialize(msg, type_name)
            back = deserialize(data, type_name)
            assert serialize(back, type_name) == data, topic
    now, _ = moments
    back = deserialize(serialize(now.messages["markers"][1], viz.TOPIC_TYPES["markers"]), viz.TOPIC_TYPES["markers"])
    assert [(m.ns, m.id, m.type, len(m.points)) for m in back.markers] == [
        (m.ns, m.id, m.type, len(m.points)) for m in now.messages["markers"][1].markers]


def test_once_stopped_for_stale_data_nothing_stale_is_drawn(moments):
    _, stopped = moments
    status = json.loads(stopped.messages["tree_status"][1].data)
    stop = status["root"]["children"][1]
    assert stop["name"] == "Stop" and stop["status"] == "SUCCESS"
    assert isinstance(stopped.values["space"], InteractionSpace)  # still on the blackboard ...
    array = stopped.messages["markers"][1]
    assert [m.action for m in array.markers] == [array.markers[0].DELETEALL]  # ... but not drawn
    assert json.loads(stopped.messages["group"][1].data)["in_force"] is False
    assert json.loads(stopped.messages["cell"][1].data)["in_force"] is False
    assert "reasoner_image" not in stopped.messages  # no grid in force: no picture


def test_only_wanted_and_due_topics_are_built():
    values: dict[str, Any] = {}
    visuals = viz.TreeVisuals(read=values.get)
    assert [topic for topic, _, _ in visuals.messages(10.0, ["group"])] == ["group"]
    assert visuals.built == {"group": 1}
    for t in (10.0, 10.5, 10.99, 11.0, 12.5):  # tree_status at most once a second of the given clock
        visuals.messages(t, ["tree_status"])
    assert visuals.built["tree_status"] == 3
    visuals.messages(5.0, ["tree_status"])  # the clock went back (a new run): due again
    assert visuals.built["tree_status"] == 4
    with pytest.raises(ValueError, match="unknown visualisation topics \\['marker'\\]"):
        visuals.messages(1.0, ["marker"])
    with pytest.raises(ValueError, match="unknown topics"):
        viz.TreeVisuals(read=values.get, periods={"image": 1.0})


def test_without_a_tree_values_are_judged_by_their_stamps_and_odd_ones_ignored():
    group = Group(members=frozenset({1}), t=9.5)
    values: dict[str, Any] = {"/group": group, "/tracks": ("not a track", 3),
                              "/best_trajectory": np.full((5, 3), np.nan)}
    visuals = viz.TreeVisuals(read=values.get, cbf_radius_m=1.0)
    b = visuals.beliefs(10.0)
    assert b.group == group and b.tracks == () and b.path is None
    assert visuals.beliefs(12.0).group is None  # 2.5 s old: not current
    (_, _, array), = visuals.messages(10.0, ["markers"])
    assert [m.ns for m in array.markers] == [""]  # a group nobody is seen of: nothing to draw
    status = json.loads(visuals.messages(10.0, ["tree_status"])[0][2].data)
    assert status["blackboard"]["/group"]["members"] == [1]


def test_the_vlm_picture_is_published_when_a_reasoner_kept_one(moments):
    """A reasoner that keeps what it sent (``last_space_png``) is shown as it is, with its scene time."""
    now, _ = moments
    picture = now.values["picture"]

    class Kept:
        last_space_png = (7.25, render.encode_png(picture[:100, :120]))

    class Wrapper:  # as a fault filter wraps the real reasoner
        inner = Kept()

    class Service:
        reasoner = Wrapper()

    class FakeRuntime:
        root = None
        tree = None
        rate_hz = 10.0
        context = Context(io=None, clock=None, services={"reasoner:vlm": Service(), "other": object()})

    visuals = viz.TreeVisuals(FakeRuntime(), read={}.get)
    ((_, _, image),) = visuals.messages(8.0, ["reasoner_image"])
    assert (image.height, image.width) == (100, 120)
    assert image.header.stamp.sec == 7 and image.header.stamp.nanosec == 250_000_000
    np.testing.assert_array_equal(np.asarray(image.data).reshape(100, 120, 3), picture[:100, :120])


def test_source_kinds():
    assert source_kind("vlm:openai") == "vlm"
    assert source_kind("vlm:simulated") == "vlm"
    assert source_kind("vlm:geometric") == "geometric"
    assert source_kind("geometric (fallback: answer stale)") == "geometric"
    assert source_kind("fixed") == "fixed"
    assert source_kind("held (no reasoner names a group)") == "held"
    assert source_kind("frozen: group lost") == "frozen"
    assert source_kind("") == "unknown"


def test_hull_of_degenerate_groups():
    np.testing.assert_allclose(convex_hull(np.array([[1.0, 2.0]])), [[1.0, 2.0]])
    np.testing.assert_allclose(convex_hull(np.array([[0, 0], [1, 1], [2, 2.0]])), [[0, 0], [2, 2]])
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]])
    np.testing.assert_allclose(convex_hull(square), [[0, 0], [1, 0], [1, 1], [0, 1]])
    one = Beliefs(t=1.0, tracks=(Track(id=7, t=1.0, x=2.0, y=3.0),), group=Group(members=frozenset({7}), t=1.0))
    ring = next(m for m in marker_array(one).markers if m.ns == NS_GROUP and m.type == m.LINE_STRIP)
    pts = np.array([(p.x, p.y) for p in ring.points])
    np.testing.assert_allclose(np.hypot(pts[:, 0] - 2.0, pts[:, 1] - 3.0), 0.6)  # one member: a ring


@pytest.mark.slow
def test_attached_to_a_node_markers_reach_a_subscriber_and_the_unwatched_picture_is_never_built(monkeypatch):
    rclpy = pytest.importorskip("rclpy")
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String
    from visualization_msgs.msg import MarkerArray

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=200 + os.getpid() % 15)  # test_ros_node uses 100-199
    runtime, clock, sim, _ = _companion_in_sim()
    try:
        node = rclpy.create_node("viz_under_test", context=context)
        listener = rclpy.create_node("viz_listener", context=context)
        markers: list[Any] = []
        statuses: list[Any] = []
        listener.create_subscription(MarkerArray, "markers", markers.append, 1)
        listener.create_subscription(String, "tree_status", statuses.append, 1)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        executor.add_node(listener)
        visuals = viz.attach_visualization(node, runtime)
        deadline = time.monotonic() + 60.0  # a generous phase timeout, never a measurement
        while not (markers and statuses) and time.monotonic() < deadline:
            _tick(runtime, clock, 0.1)
            executor.spin_once(timeout_sec=0.05)
        assert markers and statuses, "no MarkerArray or status reached the subscriber"
        last = markers[-1]
        assert last.markers[0].action == 3  # DELETEALL
        assert {m.ns for m in last.markers} >= {NS_TRACKS, NS_TRACK_IDS}
        assert json.loads(statuses[-1].data)["tree"] == "Companion"
        assert visuals.built["markers"] >= 1 and visuals.built["tree_status"] >= 1
        assert visuals.built["reasoner_image"] == 0 and visuals.built["group"] == 0  # nobody listens to them
        executor.shutdown(timeout_sec=1.0)
        listener.destroy_node()
        node.destroy_node()
    finally:
        runtime.shutdown()
        sim.close()
        rclpy.shutdown(context=context)



def test_stamps_and_lifetimes_carry_rounded_nanoseconds_into_the_seconds():
    from bt_companion.ros import markers

    for t, want in ((0.9999999999, (1, 0)), (2.5, (2, 500_000_000)), (3.0000000004, (3, 0)), (1e-9, (0, 1))):
        stamp, life = markers.stamp_msg(t), markers._duration(t)
        assert (stamp.sec, stamp.nanosec) == want and (life.sec, life.nanosec) == want
        assert 0 <= stamp.nanosec < 1_000_000_000
    assert (markers.stamp_msg(-1.0).sec, markers.stamp_msg(float("nan")).nanosec) == (0, 0)
