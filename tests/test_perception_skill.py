"""DetectPeople in a loaded tree: oracle passthrough, the LiDAR path, one run per scan."""

from __future__ import annotations

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from bt_companion.io import SensorExtrinsic, SensorFrame
from bt_companion.model import RobotState, Track
from bt_companion.perception.synthetic import cast, person
from bt_companion.tree.clock import ManualClock
from bt_companion.tree.context import Context
from bt_companion.tree.loader import load_tree
from bt_companion.tree.runtime import Runtime

TREE = """
format: bt_companion/1
main: Perceive
trees:
  Perceive:
    root:
      type: DetectPeople
      params: {birth_hits: 2}
      in: {frame: "{frame}"}
      out: {tracks: "{tracks}", obstacles: "{obstacles}"}
"""


class _FrameIO:
    """A RobotIO stand-in: the test sets the frame the tree will find."""

    def __init__(self) -> None:
        self.frame: SensorFrame | None = None

    def read(self) -> SensorFrame:
        assert self.frame is not None
        return self.frame

    def command(self, cmd: object) -> None:
        pass


@pytest.fixture()
def runtime(tmp_path):
    path = tmp_path / "perceive.yaml"
    path.write_text(TREE)
    py_trees.blackboard.Blackboard.clear()
    tree = load_tree(path)
    rt = Runtime(tree=tree, context=Context(io=_FrameIO(), clock=ManualClock()))
    rt.setup()
    yield rt
    rt.shutdown()
    py_trees.blackboard.Blackboard.clear()


def _set_frame(frame: SensorFrame) -> None:
    py_trees.blackboard.Blackboard.set("/frame", frame)


def test_fails_until_a_frame_arrives(runtime):
    assert runtime.tick_once() == Status.FAILURE


def test_oracle_tracks_pass_through(runtime):
    robot = RobotState(t=1.0, x=0.0, y=0.0, yaw=0.0)
    tracks = (Track(id=7, t=1.0, x=2.0, y=1.0), Track(id=8, t=1.0, x=3.0, y=-1.0))
    obstacles = np.array([[5.0, 5.0], [5.1, 5.0]])
    _set_frame(SensorFrame(t=1.0, robot=robot, tracks=tracks, obstacles=obstacles, mode="oracle"))
    assert runtime.tick_once() == Status.SUCCESS
    assert Runtime.blackboard_get("/tracks") == tracks
    np.testing.assert_array_equal(Runtime.blackboard_get("/obstacles"), obstacles)


def test_oracle_without_obstacles_gives_empty_layer(runtime):
    robot = RobotState(t=0.0, x=0.0, y=0.0, yaw=0.0)
    _set_frame(SensorFrame(t=0.0, robot=robot, tracks=(), mode="oracle"))
    assert runtime.tick_once() == Status.SUCCESS
    assert Runtime.blackboard_get("/obstacles").shape == (0, 2)


def test_lidar_frames_become_tracks_in_odom_once_per_scan(runtime):
    """The robot at (10, 5) facing +y sees a person 3 m ahead: the track is at (10, 8) in odom."""
    ext = SensorExtrinsic(x=0.0, y=0.0, z=0.4, yaw=0.0)
    pts = cast(person(3.0, 0.0), sensor_z_m=ext.z)
    robot = RobotState(t=0.0, x=10.0, y=5.0, yaw=np.pi / 2)
    skill = runtime.root
    for k in range(3):
        t = 0.1 * k
        _set_frame(SensorFrame(t=t, robot=robot, points=pts, points_t=t, extrinsic=ext))
        assert runtime.tick_once() == Status.SUCCESS
        assert runtime.tick_once() == Status.SUCCESS  # same scan again: not reprocessed
    assert skill._perception.tracker.time == pytest.approx(0.2)
    assert [tr.hits for tr in skill._perception.tracker._tracks] == [3]  # 3 scans, 6 ticks
    tracks = Runtime.blackboard_get("/tracks")
    assert len(tracks) == 1
    assert tracks[0].x == pytest.approx(10.0, abs=0.1)
    assert tracks[0].y == pytest.approx(8.0, abs=0.1)
    assert tracks[0].history.shape[1] == 3


def test_bad_parameters_fail_at_load_time(tmp_path):
    from bt_companion.tree.loader import TreeLoadError

    path = tmp_path / "bad.yaml"
    path.write_text(TREE.replace("{birth_hits: 2}", "{detector: yolo}"))
    with pytest.raises(TreeLoadError, match="detector"):
        load_tree(path)
    # a missing checkpoint is found when the tree loads (the detector is built in __init__),
    # as a file:line error, not when the run starts
    path.write_text(TREE.replace("{birth_hits: 2}", "{detector: learned, weights: /nonexistent/pillars.pt}"))
    with pytest.raises(TreeLoadError, match=r"bad\.yaml:\d+ .*DetectPeople.*weights not found"):
        load_tree(path)
    path.write_text(TREE.replace("{birth_hits: 2}", "{death_timeout_s: 0}"))
    with pytest.raises(TreeLoadError, match=r"parameter 'death_timeout_s' must be > 0, got 0"):
        load_tree(path)
