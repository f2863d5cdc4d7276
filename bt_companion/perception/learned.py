"""The learned-detector slot: a PointPillars-style network in torch, loaded from a checkpoint.

The paper detects people with PointPillars (Lang et al., CVPR 2019). No trained weights
can be had offline here, so the classical detector is the default; this module is the
slot where trained weights plug in, with real loading code and a real forward pass:

1. **Pillars.** Points in the sensor's horizontal frame are binned into vertical pillars
   of ``pillar_m`` on a square grid; each point gets the PointPillars features (its
   coordinates, its offset from its pillar's mean, its offset from the pillar centre), at
   most ``max_points`` per pillar and ``max_pillars`` pillars.
2. **Pillar feature net.** A shared Linear + BatchNorm + ReLU per point, max-pooled per
   pillar, scattered back onto the grid as a C-channel bird's-eye pseudo-image.
3. **Backbone and head.** A small two-scale 2D CNN and a CenterPoint-style head: a person
   heatmap and a sub-cell offset, decoded by 3x3 max-pool peak picking. Person centres are
   points, so no anchors or box regression are needed.

Checkpoints are ``{"format": FORMAT, "config": {...}, "state_dict": {...}}`` written by
``save_checkpoint``; a bare state dict (for the default config) is accepted as well. They
are read with ``torch.load(weights_only=True)``, so a checkpoint cannot run code, and any
mismatch is a ConfigError naming the file.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from bt_companion.errors import ConfigError
from bt_companion.model import Pose2D
from bt_companion.perception.detect import ClassicalDetector, DetectorConfig, grid_cells
from bt_companion.perception.types import Detection, DetectionResult

FORMAT = "bt_companion.pillars/1"
N_FEATURES = 8  # x, y, z, dx/dy/dz to the pillar mean, dx/dy to the pillar centre


@dataclass(frozen=True)
class PillarConfig:
    """Grid and network sizes; the grid is centred on the sensor."""

    half_extent_m: float = 12.8
    pillar_m: float = 0.2
    max_points: int = 24
    max_pillars: int = 8000
    pfn_channels: int = 32
    backbone_channels: int = 32
    score_threshold: float = 0.5
    max_detections: int = 64

    @property
    def grid(self) -> int:
        return round(2 * self.half_extent_m / self.pillar_m)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> PillarConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown pillar config key(s) {unknown}")
        return cls(**values)


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class PillarNet(nn.Module):
    """Pillar feature net + two-scale backbone + heatmap/offset head."""

    def __init__(self, config: PillarConfig | None = None) -> None:
        super().__init__()
        self.config = config or PillarConfig()
        c, b = self.config.pfn_channels, self.config.backbone_channels
        self.pfn = nn.Linear(N_FEATURES, c, bias=False)
        self.pfn_norm = nn.BatchNorm1d(c)
        self.block1 = nn.Sequential(_conv(c, b), _conv(b, b))
        self.block2 = nn.Sequential(_conv(b, 2 * b, stride=2), _conv(2 * b, 2 * b))
        self.up2 = nn.Sequential(
            nn.ConvTranspose2d(2 * b, b, 2, stride=2, bias=False), nn.BatchNorm2d(b), nn.ReLU(inplace=True)
        )
        head_conv = _conv(2 * b, b)
        head_out = nn.Conv2d(b, 3, 1)
        self.head = nn.Sequential(head_conv, head_out)
        assert head_out.bias is not None  # Conv2d's bias=True default
        with torch.no_grad():  # CenterNet's prior: start with a low person probability everywhere
            head_out.bias[0].fill_(-2.19)

    def forward(self, features: torch.Tensor, mask: torch.Tensor, coords: torch.Tensor) -> torch.Tensor:
        """features (P, N, 8), mask (P, N) bool, coords (P, 2) long (ix, iy) -> (3, G, G) head maps."""
        cfg = self.config
        g = cfg.grid
        p, n, _ = features.shape
        x = self.pfn(features.reshape(p * n, N_FEATURES))
        x = torch.relu(self.pfn_norm(x)).reshape(p, n, -1)
        x = x.masked_fill(~mask[:, :, None], 0.0).amax(dim=1)  # ReLU output >= 0, so 0 is neutral
        canvas = x.new_zeros((cfg.pfn_channels, g * g))
        canvas[:, coords[:, 1] * g + coords[:, 0]] = x.T
        canvas = canvas.reshape(1, cfg.pfn_channels, g, g)
        f1 = self.block1(canvas)
        f2 = self.up2(self.block2(f1))
        return self.head(torch.cat([f1, f2], dim=1))[0]


def pillarize(xyz: np.ndarray, config: PillarConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Points (N, 3) in the sensor-centred horizontal frame -> PointPillars inputs."""
    g, size, half = config.grid, config.pillar_m, config.half_extent_m
    ij = np.floor((xyz[:, :2] + half) / size).astype(np.int64)
    inside = ((ij >= 0) & (ij < g)).all(axis=1)
    xyz, ij = xyz[inside], ij[inside]
    if xyz.shape[0] == 0:
        return (
            torch.zeros((0, config.max_points, N_FEATURES)),
            torch.zeros((0, config.max_points), dtype=torch.bool),
            torch.zeros((0, 2), dtype=torch.long),
        )
    flat = ij[:, 1] * g + ij[:, 0]
    order = np.argsort(flat, kind="stable")
    flat, xyz = flat[order], xyz[order]
    uniq, first, counts = np.unique(flat, return_index=True, return_counts=True)
    group = np.repeat(np.arange(uniq.shape[0]), counts)  # flat is sorted: groups are runs
    rank = np.arange(flat.shape[0]) - first[group]
    new_id = np.arange(uniq.shape[0])
    if uniq.shape[0] > config.max_pillars:  # keep the best-sampled pillars
        keep = np.sort(np.argsort(-counts, kind="stable")[: config.max_pillars])
        new_id = np.full(uniq.shape[0], -1)
        new_id[keep] = np.arange(keep.shape[0])
        uniq = uniq[keep]
    pillar_of = new_id[group]
    sel = (pillar_of >= 0) & (rank < config.max_points)
    pid, slot, pts = pillar_of[sel], rank[sel], xyz[sel]
    n_pillars = uniq.shape[0]
    sums = np.zeros((n_pillars, 3))
    np.add.at(sums, pid, pts)
    used = np.bincount(pid, minlength=n_pillars).astype(float)
    mean = sums / np.maximum(used, 1.0)[:, None]
    cx = (uniq % g + 0.5) * size - half
    cy = (uniq // g + 0.5) * size - half
    feats = np.zeros((n_pillars, config.max_points, N_FEATURES), dtype=np.float32)
    feats[pid, slot, 0:3] = pts
    feats[pid, slot, 3:6] = pts - mean[pid]
    feats[pid, slot, 6] = pts[:, 0] - cx[pid]
    feats[pid, slot, 7] = pts[:, 1] - cy[pid]
    mask = np.zeros((n_pillars, config.max_points), dtype=bool)
    mask[pid, slot] = True
    coords = np.stack([uniq % g, uniq // g], axis=1)
    return torch.from_numpy(feats), torch.from_numpy(mask), torch.from_numpy(coords)


def decode(maps: torch.Tensor, config: PillarConfig) -> list[tuple[float, float, float]]:
    """Head maps (3, G, G) -> [(x, y, score)] in the sensor-centred frame, best first."""
    heat = torch.sigmoid(maps[0])
    peaks = heat == torch.nn.functional.max_pool2d(heat[None, None], 3, stride=1, padding=1)[0, 0]
    score = torch.where(peaks & (heat >= config.score_threshold), heat, torch.zeros_like(heat))
    k = min(config.max_detections, score.numel())
    vals, idx = torch.topk(score.flatten(), k)
    out = []
    g, size, half = config.grid, config.pillar_m, config.half_extent_m
    for v, i in zip(vals.tolist(), idx.tolist(), strict=True):
        if v <= 0.0:
            break
        iy, ix = divmod(i, g)
        ox, oy = maps[1, iy, ix].item(), maps[2, iy, ix].item()
        out.append(((ix + 0.5 + ox) * size - half, (iy + 0.5 + oy) * size - half, v))
    return out


def save_checkpoint(model: PillarNet, path: str | Path) -> None:
    """Write ``model`` with its config so ``load_checkpoint`` rebuilds it exactly."""
    blob = {"format": FORMAT, "config": asdict(model.config), "state_dict": model.state_dict()}
    torch.save(blob, str(path))


def load_checkpoint(path: str | Path) -> PillarNet:
    """Rebuild a PillarNet from a checkpoint; ConfigError (naming the file) on any problem."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"learned detector weights not found: {p}")
    try:
        blob = torch.load(str(p), map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for a corrupt or foreign file
        raise ConfigError(f"cannot read learned detector weights {p}: {type(exc).__name__}: {exc}") from exc
    if isinstance(blob, dict) and "state_dict" in blob:
        if blob.get("format") != FORMAT:
            raise ConfigError(f"{p}: checkpoint format {blob.get('format')!r}, expected {FORMAT!r}")
        try:
            config = PillarConfig.from_dict(dict(blob.get("config", {})))
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{p}: bad checkpoint config: {exc}") from exc
        state = blob["state_dict"]
    elif isinstance(blob, dict) and all(isinstance(v, torch.Tensor) for v in blob.values()):
        config, state = PillarConfig(), blob
    else:
        raise ConfigError(f"{p}: not a PillarNet checkpoint (expected a dict with 'state_dict')")
    model = PillarNet(config)
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        first = str(exc).splitlines()[0] if str(exc) else "state dict mismatch"
        raise ConfigError(f"{p}: weights do not fit the PillarNet architecture: {first}") from exc
    model.eval()
    return model


class LearnedDetector:
    """Detector protocol around a PillarNet; obstacles are the band points away from people."""

    name = "learned"

    def __init__(self, model: PillarNet, obstacle_config: DetectorConfig | None = None,
                 person_clearance_m: float = 0.35) -> None:
        self.model = model.eval()
        self._pre = ClassicalDetector(obstacle_config or DetectorConfig())
        self.person_clearance_m = person_clearance_m

    @classmethod
    def from_checkpoint(
        cls, path: str | Path, obstacle_config: DetectorConfig | None = None
    ) -> LearnedDetector:
        """Load the network from ``path`` (see ``load_checkpoint``)."""
        return cls(load_checkpoint(path), obstacle_config=obstacle_config)

    def detect(self, points: np.ndarray, sensor: Pose2D, sensor_z_m: float = 0.4) -> DetectionResult:
        """Run the network on the cropped, ground-free cloud; NaN/inf rows and empty clouds are fine."""
        pts = self._pre.preprocess(points, sensor)
        if pts.shape[0] == 0:
            return DetectionResult(detections=(), obstacles=np.zeros((0, 2)))
        c, s = math.cos(sensor.yaw), math.sin(sensor.yaw)
        dx, dy = pts[:, 0] - sensor.x, pts[:, 1] - sensor.y
        local = np.stack([c * dx + s * dy, -s * dx + c * dy, pts[:, 2]], axis=1).astype(np.float32)
        feats, mask, coords = pillarize(local, self.model.config)
        if feats.shape[0] == 0:
            return DetectionResult(detections=(), obstacles=grid_cells(pts[:, :2], self._pre.config.cell_m))
        with torch.inference_mode():
            maps = self.model(feats, mask, coords)
        found = decode(maps, self.model.config)
        dets = tuple(
            Detection(x=sensor.x + c * lx - s * ly, y=sensor.y + s * lx + c * ly, score=score)
            for lx, ly, score in found
        )
        xy = pts[:, :2]
        if dets:
            centres = np.array([[d.x, d.y] for d in dets])
            d2 = ((xy[:, None, :] - centres[None, :, :]) ** 2).sum(axis=2).min(axis=1)
            xy = xy[d2 > self.person_clearance_m**2]
        return DetectionResult(detections=dets, obstacles=grid_cells(xy, self._pre.config.cell_m))


__all__ = ["FORMAT", "LearnedDetector", "PillarConfig", "PillarNet", "decode", "load_checkpoint", "pillarize",
           "save_checkpoint"]
