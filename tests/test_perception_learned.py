"""The learned-detector slot: checkpoints round-trip, bad files fail clearly, the Detector contract holds."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from bt_companion.errors import ConfigError
from bt_companion.io import SensorExtrinsic
from bt_companion.model import Pose2D
from bt_companion.perception.factory import make_detector
from bt_companion.perception.learned import (
    LearnedDetector,
    PillarConfig,
    PillarNet,
    load_checkpoint,
    pillarize,
    save_checkpoint,
)
from bt_companion.perception.synthetic import cast, person
from bt_companion.perception.transform import sensor_to_odom
from bt_companion.perception.types import Detector

SMALL = PillarConfig(half_extent_m=6.4, pillar_m=0.2, pfn_channels=8, backbone_channels=8, score_threshold=0.0,
                     max_detections=5)


def _random_model(seed: int = 0) -> PillarNet:
    torch.manual_seed(seed)
    model = PillarNet(SMALL)
    with torch.no_grad():  # randomise the BatchNorm statistics too, so they must be saved and loaded
        for m in model.modules():
            if isinstance(m, (torch.nn.BatchNorm1d, torch.nn.BatchNorm2d)):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 1.5)
    return model.eval()


def _cloud():
    pts = cast(person(3.0, 0.5) + person(-2.0, -1.0), sensor_z_m=0.4, noise_m=0.01)
    return sensor_to_odom(pts, Pose2D(1.0, 2.0, 0.3), SensorExtrinsic(z=0.4))


@pytest.mark.slow
def test_checkpoint_round_trip_gives_identical_detections(tmp_path):
    model = _random_model()
    path = tmp_path / "pillars.pt"
    save_checkpoint(model, path)
    loaded = load_checkpoint(path)
    assert loaded.config == SMALL
    for key, value in model.state_dict().items():
        assert torch.equal(value, loaded.state_dict()[key]), key
    odom, sensor = _cloud()
    a = LearnedDetector(model).detect(odom, sensor)
    b = make_detector("learned", weights=str(path)).detect(odom, sensor)
    assert isinstance(make_detector("learned", weights=str(path)), Detector)
    assert len(a.detections) == SMALL.max_detections  # threshold 0: the top-k peaks come back
    assert [(d.x, d.y, d.score) for d in a.detections] == [(d.x, d.y, d.score) for d in b.detections]
    other = LearnedDetector(_random_model(seed=1)).detect(odom, sensor)
    assert [(d.x, d.y) for d in other.detections] != [(d.x, d.y) for d in a.detections]


def test_bare_state_dict_loads_with_the_default_config(tmp_path):
    torch.manual_seed(0)
    model = PillarNet()
    path = tmp_path / "bare.pt"
    torch.save(model.state_dict(), path)
    assert load_checkpoint(path).config == PillarConfig()


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "not found"),
        (b"not a torch file", "cannot read"),
        ({"format": "other/1", "config": {}, "state_dict": {}}, "checkpoint format"),
        ({"format": "bt_companion.pillars/1", "config": {"pillar_size": 1}, "state_dict": {}}, "bad checkpoint config"),
        ([1, 2, 3], "not a PillarNet checkpoint"),
    ],
)
def test_bad_checkpoints_are_config_errors_naming_the_file(tmp_path, content, message):
    path = tmp_path / "weights.pt"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        torch.save(content, path)
    with pytest.raises(ConfigError, match=message) as info:
        load_checkpoint(path)
    assert "weights.pt" in str(info.value)


def test_weights_for_another_architecture_are_refused(tmp_path):
    model = _random_model()
    path = tmp_path / "mismatch.pt"
    bigger = replace(SMALL, backbone_channels=16)
    torch.save({"format": "bt_companion.pillars/1", "config": vars(bigger) | {},
                "state_dict": model.state_dict()}, path)
    with pytest.raises(ConfigError, match="do not fit"):
        load_checkpoint(path)


def test_pillarize_caps_points_and_features_are_pillar_relative():
    cfg = replace(SMALL, max_points=4)
    xyz = np.array([[0.05, 0.05, 1.0]] * 10 + [[1.01, -0.99, 0.5]], dtype=np.float32)
    feats, mask, coords = pillarize(xyz, cfg)
    assert feats.shape == (2, 4, 8)
    assert mask.sum().item() == 5  # 4 of the 10 in the first pillar, 1 in the second
    assert coords.dtype == torch.long
    first = int(np.flatnonzero((coords[:, 0] == 32).numpy() & (coords[:, 1] == 32).numpy())[0])
    assert torch.allclose(feats[first, 0, 3:6], torch.zeros(3), atol=1e-6)  # offset to its pillar's mean


def test_empty_and_nan_clouds():
    det = LearnedDetector(_random_model())
    sensor = Pose2D(0.0, 0.0, 0.0)
    assert det.detect(np.zeros((0, 3), dtype=np.float32), sensor).detections == ()
    assert det.detect(np.full((5, 3), np.nan, dtype=np.float32), sensor).detections == ()
