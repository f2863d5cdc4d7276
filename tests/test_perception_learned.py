"""The learned detector: piece features, checkpoints, bad files, the shipped weights on real sim scans."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from bt_companion.errors import ConfigError
from bt_companion.model import Pose2D
from bt_companion.perception.detect import DetectorConfig
from bt_companion.perception.factory import default_weights_path, make_detector
from bt_companion.perception.learned import (
    FORMAT,
    N_PIECE_FEATURES,
    N_POINT_FEATURES,
    LearnedDetector,
    PieceNet,
    PointNetConfig,
    load_checkpoint,
    piece_batch,
    predict,
    sample_slots,
    save_checkpoint,
)
from bt_companion.perception.types import Detector

SMALL = PointNetConfig(n_points=16, point_channels=(8, 16), head_channels=8, score_threshold=0.0)


def _random_model(seed: int = 0, config: PointNetConfig = SMALL) -> PieceNet:
    torch.manual_seed(seed)
    model = PieceNet(config)
    with torch.no_grad():  # randomise the BatchNorm statistics too, so they must be saved and loaded
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm1d):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 1.5)
    return model.eval()


def _body(x: float, y: float, n: int = 200, seed: int = 0) -> np.ndarray:
    """A crude body-like column of points (odom, z above ground) for feature and contract tests."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-math.pi / 2, math.pi / 2, n) + math.atan2(-y, -x)  # the half facing the sensor at 0
    r = rng.uniform(0.12, 0.2, n)
    return np.stack([x + r * np.cos(a), y + r * np.sin(a), rng.uniform(0.15, 1.7, n)], axis=1)


# -- formulas ------------------------------------------------------------------------------


def test_sample_slots_are_evenly_strided_and_repeat_when_short():
    slots = sample_slots(np.array([3, 6, 12]), 6)
    assert slots[0].tolist() == [0, 0, 1, 1, 2, 2]  # floor((k + 1/2) * 3 / 6)
    assert slots[1].tolist() == [0, 1, 2, 3, 4, 5]
    assert slots[2].tolist() == [1, 3, 5, 7, 9, 11]
    assert sample_slots(np.array([1]), 4).tolist() == [[0, 0, 0, 0]]


def test_piece_frame_is_centroid_centred_with_x_along_the_sensor_ray():
    pts = np.array([[-0.1, 5.0, 1.0], [0.1, 5.0, 0.5], [0.0, 5.2, 1.5], [0.0, 4.8, 0.2]])
    cfg = PointNetConfig(n_points=4)
    batch = piece_batch(pts, [np.arange(4)], np.array([0.0, 0.0]), 0.4, cfg)
    np.testing.assert_allclose(batch.centroid, [[0.0, 5.0]], atol=1e-12)
    np.testing.assert_allclose(batch.ray, [[0.0, 1.0]], atol=1e-12)
    f = batch.points[0]  # (F, N), points sorted by height: z 0.2, 0.5, 1.0, 1.5
    assert f.shape == (N_POINT_FEATURES, 4)
    np.testing.assert_allclose(f[2], [0.2, 0.5, 1.0, 1.5], atol=1e-6)  # z
    np.testing.assert_allclose(f[0], [-0.2, 0.0, 0.0, 0.2], atol=1e-6)  # along the ray (+y)
    np.testing.assert_allclose(f[1], [0.0, -0.1, 0.1, 0.0], atol=1e-6)  # across, positive to the left (-x)
    np.testing.assert_allclose(f[3], [1.3, 1.0, 0.5, 0.0], atol=1e-6)  # under the top
    np.testing.assert_allclose(f[4], np.hypot(f[0], f[1]), atol=1e-6)
    near = 4.8  # the nearest point's range sets the visible top: 0.4 + 4.8 tan 52 deg, capped at 3 m
    visible_top = min(0.4 + near * math.tan(math.radians(52)), 3.0)
    np.testing.assert_allclose(batch.scalars[0], [0.5, math.log1p(4) / 6, visible_top / 3, 0.0], rtol=1e-6)
    assert batch.scalars.shape == (1, N_PIECE_FEATURES)
    assert batch.count.tolist() == [4]
    assert batch.top.tolist() == [1.5]
    np.testing.assert_allclose(batch.width, [0.2], atol=1e-12)  # extent across the ray
    assert batch.hidden.tolist() == [0.0]  # nothing nearer


def test_piece_frame_round_trips_and_rotates_with_the_bearing():
    pts = np.concatenate([_body(4.0, 3.0, seed=1), _body(-2.0, -6.0, seed=2)])
    pieces = [np.arange(200), np.arange(200, 400)]
    batch = piece_batch(pts, pieces, np.array([0.5, -0.5]), 0.4, PointNetConfig())
    xy = np.array([[4.1, 2.9], [-2.2, -6.1]])
    np.testing.assert_allclose(batch.to_odom(batch.to_piece(xy)), xy, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(batch.ray, axis=1), 1.0)
    # the same body seen at another bearing (the scene turned about the sensor) gives the same features
    a = 1.1
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    turned = pts.copy()
    turned[:, :2] = (pts[:, :2] - [0.5, -0.5]) @ rot.T + [0.5, -0.5]
    again = piece_batch(turned, pieces, np.array([0.5, -0.5]), 0.4, PointNetConfig())
    np.testing.assert_allclose(again.points, batch.points, atol=1e-5)
    np.testing.assert_allclose(again.scalars, batch.scalars, atol=1e-6)


def test_sampling_is_deterministic_spans_the_height_and_ignores_input_order():
    pts = _body(5.0, 0.0, n=300)
    cfg = PointNetConfig(n_points=64)
    a = piece_batch(pts, [np.arange(300)], np.zeros(2), 0.4, cfg)
    perm = np.random.default_rng(3).permutation(300)
    b = piece_batch(pts[perm], [np.arange(300)], np.zeros(2), 0.4, cfg)
    np.testing.assert_allclose(a.points, b.points, atol=1e-6)  # sorted by height first (heights are distinct)
    z = a.points[0, 2]
    zs = np.sort(pts[:, 2])
    assert z[0] <= zs[5] and z[-1] >= zs[-5]  # the sample reaches the piece's bottom and top


def test_empty_piece_list_and_empty_piece():
    b = piece_batch(np.zeros((0, 3)), [], np.zeros(2), 0.4, SMALL)
    assert len(b) == 0 and b.points.shape == (0, N_POINT_FEATURES, SMALL.n_points)
    assert predict(_random_model(), b)[0].shape == (0,)
    with pytest.raises(ValueError, match="at least one point"):
        piece_batch(np.zeros((3, 3)), [np.arange(3), np.arange(0)], np.zeros(2), 0.4, SMALL)


def test_predict_puts_the_regressed_offset_in_the_piece_frame():
    model = _random_model()
    with torch.no_grad():  # make the head output exactly (logit 2, offset +1 along, -0.5 across) in scale units
        last = model.head[-1]
        last.weight.zero_()
        last.bias.copy_(torch.tensor([2.0, 1.0, -0.5]))
    pts = _body(0.0, 6.0)
    batch = piece_batch(pts, [np.arange(pts.shape[0])], np.zeros(2), 0.4, model.config)
    prob, centre = predict(model, batch)
    assert prob[0] == pytest.approx(1.0 / (1.0 + math.exp(-2.0)))
    s = model.config.offset_scale_m  # along the ray (about +y) by s, across (to its left, about -x) by -0.5 s
    u = batch.ray[0]
    assert u[1] > 0.99
    np.testing.assert_allclose(centre[0], batch.centroid[0] + s * u - 0.5 * s * np.array([-u[1], u[0]]), atol=1e-6)


# -- checkpoints -----------------------------------------------------------------------------


def test_checkpoint_round_trip_gives_identical_detections(tmp_path):
    model = _random_model()
    path = tmp_path / "pointnet.pt"
    save_checkpoint(model, path, extra={"note": "test"})
    loaded = load_checkpoint(path)
    assert loaded.config == SMALL
    for key, value in model.state_dict().items():
        assert torch.equal(value, loaded.state_dict()[key]), key
    odom = np.concatenate([_body(3.0, 0.5), _body(-2.0, -1.0, seed=4)]).astype(np.float32)
    sensor = Pose2D(0.0, 0.0, 0.3)
    a = LearnedDetector(model).detect(odom, sensor)
    detector = make_detector("learned", weights=str(path))
    assert isinstance(detector, Detector) and detector.name == "learned"
    b = detector.detect(odom, sensor)
    assert len(a.detections) == 2  # threshold 0: every proposal is a detection
    assert [(d.x, d.y, d.score) for d in a.detections] == [(d.x, d.y, d.score) for d in b.detections]
    other = LearnedDetector(_random_model(seed=1)).detect(odom, sensor)
    assert [(d.x, d.y, d.score) for d in other.detections] != [(d.x, d.y, d.score) for d in a.detections]


def _write(path, content) -> None:
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        torch.save(content, path)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "weights not found"),
        (b"not a torch file", "cannot read"),
        ({"format": "bt_companion.pillars/1", "config": {}, "state_dict": {}}, "checkpoint format"),
        ({"format": FORMAT, "config": {"pillar_m": 0.2}, "state_dict": {}}, "bad checkpoint config"),
        ({"format": FORMAT, "config": {"n_points": 0}, "state_dict": {}}, "bad checkpoint config"),
        ({"format": FORMAT, "config": {}, "state_dict": [1, 2]}, "not a mapping of tensors"),
        ({"format": FORMAT, "config": {}, "state_dict": {}}, "do not fit"),
        ([1, 2, 3], "not a learned detector checkpoint"),
        ({"weight": torch.zeros(3)}, "not a learned detector checkpoint"),  # a bare state dict
    ],
)
def test_bad_checkpoints_are_config_errors_naming_the_file(tmp_path, content, message):
    path = tmp_path / "weights.pt"
    _write(path, content)
    with pytest.raises(ConfigError, match=message) as info:
        load_checkpoint(path)
    assert "weights.pt" in str(info.value) and "\n" not in str(info.value)


def test_weights_for_another_architecture_or_with_nan_are_refused(tmp_path):
    model = _random_model()
    path = tmp_path / "mismatch.pt"
    torch.save({"format": FORMAT, "config": vars(replace(SMALL, head_channels=16)), "state_dict": model.state_dict()},
               path)
    with pytest.raises(ConfigError, match=r"mismatch\.pt: weights do not fit"):
        load_checkpoint(path)
    state = model.state_dict()
    state["head.3.bias"] = torch.tensor([math.nan, 0.0, 0.0])
    torch.save({"format": FORMAT, "config": vars(SMALL), "state_dict": state}, path)
    with pytest.raises(ConfigError, match="non-finite"):
        load_checkpoint(path)


def test_a_truncated_checkpoint_is_a_config_error(tmp_path):
    path = tmp_path / "cut.pt"
    save_checkpoint(_random_model(), path)
    path.write_bytes(path.read_bytes()[:200])
    with pytest.raises(ConfigError, match=r"cannot read learned detector weights .*cut\.pt"):
        make_detector("learned", weights=path)


# -- the detector contract ---------------------------------------------------------------------


def test_empty_nan_inf_and_huge_clouds():
    det = LearnedDetector(_random_model())
    sensor = Pose2D(0.0, 0.0, 0.0)
    assert det.detect(np.zeros((0, 3), dtype=np.float32), sensor).detections == ()
    assert det.detect(np.full((5, 3), np.nan, dtype=np.float32), sensor).detections == ()
    wild = np.array([[np.inf, 0.0, 1.0], [1e30, -1e30, 1.0], [-np.inf, np.nan, 0.5]], dtype=np.float32)
    res = det.detect(np.concatenate([wild, _body(3.0, 0.0).astype(np.float32)]), sensor)
    assert len(res.detections) == 1  # threshold 0: the one body is the one proposal
    rng = np.random.default_rng(0)  # a dense cloud: 200k points of ground and clutter
    big = np.stack([rng.uniform(-12, 12, 200_000), rng.uniform(-12, 12, 200_000), rng.uniform(0, 2.5, 200_000)], 1)
    out = det.detect(big.astype(np.float32), sensor)
    assert np.isfinite(out.obstacles).all() and all(math.isfinite(d.x) for d in out.detections)


def test_threshold_and_obstacle_layer():
    model = _random_model(config=replace(SMALL, score_threshold=1.0))  # nothing can reach probability 1 exactly
    odom = _body(3.0, 0.0).astype(np.float32)
    none = LearnedDetector(model).detect(odom, Pose2D(0.0, 0.0, 0.0))
    assert none.detections == ()
    assert none.obstacles.shape[0] > 0  # the rejected body stays an obstacle
    every = LearnedDetector(_random_model()).detect(odom, Pose2D(0.0, 0.0, 0.0))
    assert len(every.detections) == 1 and every.obstacles.shape[0] == 0  # the accepted body is no obstacle


def test_hidden_share_and_cells_ride_along_with_each_detection():
    near, far = _body(2.0, 0.0, seed=5), _body(4.0, 0.0, seed=6)  # the far body straight behind the near one
    res = LearnedDetector(_random_model()).detect(np.concatenate([near, far]).astype(np.float32), Pose2D(0.0, 0.0))
    assert len(res.detections) == 2 and len(res.detection_cells) == 2
    by_range = sorted(zip(res.detections, res.detection_cells, strict=True), key=lambda dc: dc[0].x)
    (d_near, _), (d_far, _) = by_range
    assert d_near.hidden_frac == 0.0 and d_far.hidden_frac > 0.5  # seen only through the near body's shadow
    for det, cells in by_range:  # a detection's own cells, one per 0.1 m cell, none left in the obstacle layer
        assert cells.shape[1] == 2 and np.hypot(cells[:, 0] - det.x, cells[:, 1] - det.y).max() < 0.5
    assert res.obstacles.shape[0] == 0


def test_detect_restores_torch_threads():
    before = torch.get_num_threads()
    target = 1 if before > 1 else 2
    det = LearnedDetector(_random_model(), threads=target)
    seen = []
    orig = det.model.forward

    def spy(*args):
        seen.append(torch.get_num_threads())
        return orig(*args)

    det.model.forward = spy  # type: ignore[method-assign]
    det.detect(_body(3.0, 0.0).astype(np.float32), Pose2D(0.0, 0.0, 0.0))
    assert seen == [target] and torch.get_num_threads() == before


def test_factory_default_weights_and_explicit_path(tmp_path):
    assert default_weights_path().name == "pointnet_people.pt"
    path = tmp_path / "mine.pt"
    save_checkpoint(_random_model(), path)
    mine = make_detector("learned", weights=path)
    assert mine.model.config == SMALL  # type: ignore[attr-defined]
    shipped = make_detector("learned", cell_m=0.12)
    assert shipped.model.config != SMALL  # type: ignore[attr-defined]
    assert shipped.classical.config == replace(DetectorConfig(), cell_m=0.12)  # type: ignore[attr-defined]
    with pytest.raises(ConfigError, match="takes no weights"):
        make_detector("classical", weights=path)
    with pytest.raises(ConfigError, match=r"weights not found: .*nothing\.pt"):
        make_detector("learned", weights=tmp_path / "nothing.pt")


# -- the shipped weights on real simulated scans ------------------------------------------------


def _sim_scans(people: str, obstacles: str = "", scans: int = 5, seed: int = 0):
    """Scans (odom cloud, sensor pose) of a tiny scenario: the robot at the origin facing +x, nobody moving."""
    from bt_companion.perception.transform import sensor_to_odom
    from bt_companion.sim.scenario import parse_scenario
    from bt_companion.sim.simulation import SimConfig, Simulation

    text = f"""
format: bt_companion.scenario/1
name: learned_detector_test
duration_s: 10
world: {{bounds_m: {{x: [-12, 12], y: [-12, 12]}}}}
robot: {{start: [0.0, 0.0, 0.0]}}
people:
{people}
obstacles: [{obstacles}]
"""
    out = []
    with Simulation(parse_scenario(text, "test.yaml"), seed, SimConfig(perception="lidar")) as sim:
        for k in range(1, scans + 1):
            sim.advance_to(0.1 * k)
            frame = sim.sensor_frame()
            out.append(sensor_to_odom(frame.points, frame.robot, frame.extrinsic))
    return out


def _near(result, x: float, y: float, radius: float = 0.5):
    return [d for d in result.detections if math.hypot(d.x - x, d.y - y) < radius]


STANDING = "  - {{id: 1, start: [{x}, {y}], speed_mps: 1.0, path: [{{to: [{x}, {y}], wait_s: 60}}], group: companion" \
           "{extra}}}"


@pytest.mark.slow
@pytest.mark.parametrize("body", ["", ", height_m: 1.95", ", height_m: 1.15"])  # an adult, a tall man, a child
def test_shipped_weights_detect_a_body_at_5_m(body):
    detector = make_detector("learned")  # the shipped weights
    people = STANDING.format(x=5.0, y=0.0, extra=body)
    hits = 0
    for odom, sensor in _sim_scans(people):
        found = _near(detector.detect(odom, sensor), 5.0, 0.0)
        hits += len(found) == 1
        for d in found:
            assert math.hypot(d.x - 5.0, d.y) < 0.2 and d.score >= 0.5
    assert hits == 5


@pytest.mark.slow
@pytest.mark.parametrize("thing", [
    "{cylinder: {center: [5.0, 0.0], radius: 0.08, height_m: 2.5}}",  # a sign pole
    "{cylinder: {center: [5.0, 0.0], radius: 0.25, height_m: 1.0}}",  # a bin
    "{cylinder: {center: [5.0, 0.0], radius: 0.1, height_m: 1.7}}",  # a post as tall as a person
])
def test_shipped_weights_do_not_take_a_lone_pole_or_bin_at_5_m_for_a_person(thing):
    detector = make_detector("learned")
    people = STANDING.format(x=-6.0, y=6.0, extra="")  # the scenario needs someone to accompany: far behind
    for odom, sensor in _sim_scans(people, obstacles=thing):
        result = detector.detect(odom, sensor)
        assert _near(result, 5.0, 0.0, radius=1.0) == []
        assert len(_near(result, -6.0, 6.0)) == 1  # the person is still found
        assert np.hypot(result.obstacles[:, 0] - 5.0, result.obstacles[:, 1]).min() < 0.4  # the thing is an obstacle
