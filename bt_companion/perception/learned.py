"""The learned people detector: the classical clustering proposes, a small PointNet decides.

Why two stages and a point network, for a 20k-point scan on a shared CPU:

* **Proposals are cheap and rarely miss.** The classical detector's grid clustering and
  splitting (``ClassicalDetector.proposals``) cuts the scan into person-sized pieces with
  only permissive gates (point count, bottom, top within person height limits, not a
  wall). What is hard is telling which pieces are people (a 1.9 m man from a sign pole, a
  child from a bin), and that is what is learned. (On held-out training scenes a piece
  is proposed for 98-99 % of the adults and 94 % of the children a detector could see;
  the network finds 98 % of those.)
* **A PointNet scores each piece** (Qi et al., CVPR 2017): a shared per-point MLP (1x1
  convolutions), a max-pool over the piece's points and a small MLP head give a person
  logit and the offset of the body's centre from the piece's centroid. A piece is a few
  dozen points, so a network of ~20k weights does it, and every piece of a scan goes
  through one batched forward pass (about a millisecond).
* **Inputs that generalise.** Each piece is resampled to ``n_points`` points, in a frame
  centred on its centroid with x along the sensor ray (so the network sees the visible
  side of a body the same way at every bearing); per point: along, across, height, depth
  under the piece's top and horizontal distance from its axis; per piece: range, log point
  count, the top of the field of view at that range (a near body shows no head) and the
  share of its returns in the shadow of something nearer (half a body behind another is
  a person cut off, not something small: ``shape.ShadowTest``, as the classical uses). The
  resampling is deterministic (points sorted by height, evenly strided; repeated when
  fewer), so the same scan always gives the same detections.

A detection is a piece with probability >= ``score_threshold``; twins closer than
``person_min_separation_m`` are merged by the classical detector's rule, and the obstacle
layer is every occupied cell outside the accepted pieces (``ClassicalDetector.obstacle_layer``).

Checkpoints are ``{"format": FORMAT, "config": {...}, "state_dict": {...}}`` written by
``save_checkpoint``. They are read with ``torch.load(weights_only=True)``, so a checkpoint
cannot run code, and any mismatch is a ConfigError naming the file. The shipped weights
(``factory.default_weights_path()``) are trained by ``benchmarks/train_detector.py`` on
simulated scenes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from bt_companion.errors import ConfigError
from bt_companion.model import Pose2D
from bt_companion.perception.detect import ClassicalDetector, DetectorConfig
from bt_companion.perception.shape import ShadowTest
from bt_companion.perception.types import Detection, DetectionResult

FORMAT = "bt_companion.pointnet/1"
#: along, across, z, top - z, horizontal distance from the piece's vertical axis
N_POINT_FEATURES = 5
#: range / 10 m, log(1 + point count) / 6, min(visible top, 3 m) / 3 m, share of returns in a nearer thing's shadow
N_PIECE_FEATURES = 4
#: the most points a piece is resampled to (a guard against absurd checkpoint configs)
MAX_SAMPLE_POINTS = 4096


@dataclass(frozen=True)
class PointNetConfig:
    """Network sizes and the input conventions the weights were trained with."""

    n_points: int = 64
    point_channels: tuple[int, ...] = (32, 64, 128)
    head_channels: int = 64
    score_threshold: float = 0.5
    #: the sensor's upper field-of-view limit, for the "visible top" input
    fov_up_deg: float = 52.0
    #: the unit of the regressed centre offset (the head outputs offset / offset_scale_m)
    offset_scale_m: float = 0.1

    def __post_init__(self) -> None:
        if not 1 <= self.n_points <= MAX_SAMPLE_POINTS:
            raise ValueError(f"n_points must be in 1..{MAX_SAMPLE_POINTS}, got {self.n_points}")
        chans = tuple(self.point_channels)
        if not chans or not all(isinstance(c, int) and 1 <= c <= 4096 for c in chans):
            raise ValueError(f"point_channels must be 1..4096 each, got {self.point_channels!r}")
        object.__setattr__(self, "point_channels", chans)  # a list from a checkpoint becomes a tuple
        if not 1 <= self.head_channels <= 4096:
            raise ValueError(f"head_channels must be in 1..4096, got {self.head_channels}")
        if not 0.0 <= self.score_threshold <= 1.0:
            raise ValueError(f"score_threshold must be in [0, 1], got {self.score_threshold}")
        if not 0.0 < self.fov_up_deg < 90.0 or not self.offset_scale_m > 0.0:
            raise ValueError("fov_up_deg must be in (0, 90) and offset_scale_m > 0")

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> PointNetConfig:
        """Build from a checkpoint's mapping, naming unknown keys."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown pointnet config key(s) {unknown}")
        return cls(**values)


class PieceNet(nn.Module):
    """Shared per-point MLP (1x1 convolutions), max-pool, MLP head -> (logit, offset along, offset across)."""

    def __init__(self, config: PointNetConfig | None = None) -> None:
        super().__init__()
        self.config = config or PointNetConfig()
        layers: list[nn.Module] = []
        cin = N_POINT_FEATURES
        for c in self.config.point_channels:
            layers += [nn.Conv1d(cin, c, 1, bias=False), nn.BatchNorm1d(c), nn.ReLU(inplace=True)]
            cin = c
        self.point_mlp = nn.Sequential(*layers)
        h = self.config.head_channels
        self.head = nn.Sequential(
            nn.Linear(cin + N_PIECE_FEATURES, h, bias=False), nn.BatchNorm1d(h), nn.ReLU(inplace=True),
            nn.Linear(h, 3),
        )

    def forward(self, points: torch.Tensor, scalars: torch.Tensor) -> torch.Tensor:
        """points (P, N_POINT_FEATURES, n_points), scalars (P, N_PIECE_FEATURES) -> (P, 3)."""
        pooled = self.point_mlp(points).amax(dim=2)
        return self.head(torch.cat([pooled, scalars], dim=1))


@dataclass(frozen=True)
class PieceBatch:
    """The network's input for the pieces of one scan (or many), and each piece's frame.

    ``centroid`` (P, 2) and ``ray`` (P, 2, unit) define the piece frame: x along ``ray``
    (from the sensor through the centroid), y to its left. ``count``, ``top``, ``width``
    (extent across the ray) and ``hidden`` (share of returns in a nearer thing's shadow) are
    what a Detection reports.
    """

    points: np.ndarray  # (P, N_POINT_FEATURES, n_points) float32
    scalars: np.ndarray  # (P, N_PIECE_FEATURES) float32
    centroid: np.ndarray
    ray: np.ndarray
    count: np.ndarray
    top: np.ndarray
    width: np.ndarray
    hidden: np.ndarray

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def take(self, rows: np.ndarray | slice) -> PieceBatch:
        """The pieces ``rows`` picks (an index, a mask or a slice), as a batch of their own."""
        return PieceBatch(*(getattr(self, f.name)[rows] for f in fields(self)))

    def to_odom(self, offset: np.ndarray) -> np.ndarray:
        """Offsets (P, 2) in each piece's frame -> points (P, 2) in odom."""
        u = self.ray
        v = np.stack([-u[:, 1], u[:, 0]], axis=1)
        return self.centroid + offset[:, :1] * u + offset[:, 1:2] * v

    def to_piece(self, xy: np.ndarray) -> np.ndarray:
        """Points (P, 2) in odom -> offsets (P, 2) from each centroid in its piece's frame."""
        d = xy - self.centroid
        u = self.ray
        return np.stack([(d * u).sum(axis=1), d[:, 1] * u[:, 0] - d[:, 0] * u[:, 1]], axis=1)


def sample_slots(counts: np.ndarray, n_points: int) -> np.ndarray:
    """(P, n_points) indices into each piece's sorted points: evenly strided, repeated when fewer.

    Slot k of a piece of n points is floor((k + 1/2) n / n_points): every point once when
    n == n_points, each about n / n_points apart when more, each repeated when fewer.
    """
    k = (np.arange(n_points) + 0.5) / n_points
    return np.minimum(np.floor(k[None, :] * counts[:, None]).astype(np.int64), counts[:, None] - 1)


def piece_batch(points: np.ndarray, pieces: Sequence[np.ndarray], sensor_xy: np.ndarray, sensor_z_m: float,
                config: PointNetConfig) -> PieceBatch:
    """Features of ``pieces`` (index arrays into ``points`` (N, 3), z above ground); all vectorised.

    Every piece must be non-empty. Points are sorted by height within their piece (a stable
    sort) before the strided resampling, so a piece's sample spans its whole height.
    """
    p = len(pieces)
    n = config.n_points
    if p == 0:
        z2 = np.zeros((0, 2))
        return PieceBatch(np.zeros((0, N_POINT_FEATURES, n), np.float32), np.zeros((0, N_PIECE_FEATURES), np.float32),
                          z2, z2.copy(), np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros(0))
    counts = np.array([len(ix) for ix in pieces], dtype=np.int64)
    if counts.min() < 1:
        raise ValueError("piece_batch: every piece needs at least one point")
    owner = np.repeat(np.arange(p), counts)
    pts = np.asarray(points, dtype=np.float64)[np.concatenate(pieces)]
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    centroid = np.stack([np.bincount(owner, pts[:, d], minlength=p) / counts for d in (0, 1)], axis=1)
    sxy = np.asarray(sensor_xy, dtype=np.float64).reshape(2)
    ray = centroid - sxy
    dist = np.hypot(ray[:, 0], ray[:, 1])
    ray = np.where(dist[:, None] > 1e-6, ray / np.maximum(dist, 1e-6)[:, None], np.array([1.0, 0.0]))
    d = pts[:, :2] - centroid[owner]
    u = ray[owner]
    along = (d * u).sum(axis=1)
    across = d[:, 1] * u[:, 0] - d[:, 0] * u[:, 1]
    z = pts[:, 2]
    top = np.maximum.reduceat(z, starts)
    lo_across, hi_across = np.minimum.reduceat(across, starts), np.maximum.reduceat(across, starts)
    rel = pts[:, :2] - sxy
    near = np.sqrt(np.minimum.reduceat((rel * rel).sum(axis=1), starts))
    visible_top = sensor_z_m + near * math.tan(math.radians(config.fov_up_deg))
    feats = np.stack([along, across, z, top[owner] - z, np.hypot(along, across)], axis=1)
    order = np.lexsort((z, owner))  # by piece, then height; stable, so ties keep the input order
    slots = starts[:, None] + sample_slots(counts, n)
    sampled = feats[order][slots]  # (P, n, F)
    shadows = ShadowTest(np.asarray(points, dtype=np.float64), sxy, sensor_z_m)
    masks = shadows.unshadowed_many([pts[s:s + c] for s, c in zip(starts, counts, strict=True)])
    hidden = np.array([1.0 - float(m.mean()) for m in masks])
    scalars = np.stack([dist / 10.0, np.log1p(counts) / 6.0, np.minimum(visible_top, 3.0) / 3.0, hidden], axis=1)
    return PieceBatch(
        points=np.ascontiguousarray(sampled.transpose(0, 2, 1), dtype=np.float32),
        scalars=scalars.astype(np.float32), centroid=centroid, ray=ray, count=counts, top=top,
        width=hi_across - lo_across, hidden=hidden,
    )


def predict(model: PieceNet, batch: PieceBatch) -> tuple[np.ndarray, np.ndarray]:
    """Person probability (P,) and body centre (P, 2) in odom for every piece of ``batch``."""
    if len(batch) == 0:
        return np.zeros(0), np.zeros((0, 2))
    with torch.inference_mode():
        out = model(torch.from_numpy(batch.points), torch.from_numpy(batch.scalars)).double().numpy()
    prob = 1.0 / (1.0 + np.exp(-out[:, 0]))
    return prob, batch.to_odom(out[:, 1:3] * model.config.offset_scale_m)


def save_checkpoint(model: PieceNet, path: str | Path, extra: dict[str, Any] | None = None) -> None:
    """Write ``model`` with its config so ``load_checkpoint`` rebuilds it exactly.

    ``extra`` (plain data: how it was trained, its validation figures) is stored under
    ``"meta"`` and ignored by the loader.
    """
    blob: dict[str, Any] = {"format": FORMAT, "config": asdict(model.config), "state_dict": model.state_dict()}
    if extra:
        blob["meta"] = extra
    torch.save(blob, str(path))


def load_checkpoint(path: str | Path) -> PieceNet:
    """Rebuild a PieceNet from a checkpoint; ConfigError (naming the file) on any problem."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"learned detector weights not found: {p}")
    try:
        blob = torch.load(str(p), map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for a corrupt or foreign file
        first = (str(exc).strip().splitlines() or [""])[0]
        raise ConfigError(f"cannot read learned detector weights {p}: not a torch checkpoint, or truncated "
                          f"({type(exc).__name__}: {first})") from exc
    if not (isinstance(blob, dict) and "state_dict" in blob and "format" in blob):
        raise ConfigError(f"{p}: not a learned detector checkpoint (expected a dict with 'format', 'config' and "
                          f"'state_dict', as save_checkpoint writes)")
    if blob["format"] != FORMAT:
        raise ConfigError(f"{p}: checkpoint format {blob['format']!r}, expected {FORMAT!r}")
    try:
        config = PointNetConfig.from_dict(dict(blob.get("config") or {}))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{p}: bad checkpoint config: {exc}") from exc
    state = blob["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ConfigError(f"{p}: 'state_dict' is not a mapping of tensors")
    bad = [k for k, v in state.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())]
    if bad:
        raise ConfigError(f"{p}: weights hold non-finite values (in {bad[0]})")
    model = PieceNet(config)
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        first = (str(exc).strip().splitlines() or ["state dict mismatch"])[0]
        raise ConfigError(f"{p}: weights do not fit the PieceNet architecture: {first}") from exc
    return model.eval()


class LearnedDetector:
    """Detector protocol: classical proposals scored by a PieceNet (see the module docstring).

    ``threads``: torch's intra-op threads during the forward pass, restored after (None:
    leave torch's setting). One by default, as the planner does: the batch is small, and on
    a CPU shared with other busy processes OpenMP's parallel regions wait for descheduled
    workers.
    """

    name = "learned"

    def __init__(self, model: PieceNet, detector_config: DetectorConfig | None = None,
                 threads: int | None = 1) -> None:
        self.model = model.eval()
        self.classical = ClassicalDetector(detector_config or DetectorConfig())
        self.threads = threads

    @classmethod
    def from_checkpoint(cls, path: str | Path, detector_config: DetectorConfig | None = None,
                        threads: int | None = 1) -> LearnedDetector:
        """Load the network from ``path`` (see ``load_checkpoint``)."""
        return cls(load_checkpoint(path), detector_config=detector_config, threads=threads)

    def score(self, batch: PieceBatch) -> tuple[np.ndarray, np.ndarray]:
        """``predict`` under this detector's thread setting."""
        n = self.threads
        if n is None or n == torch.get_num_threads():
            return predict(self.model, batch)
        old = torch.get_num_threads()
        torch.set_num_threads(n)
        try:
            return predict(self.model, batch)
        finally:
            torch.set_num_threads(old)

    def detect(self, points: np.ndarray, sensor: Pose2D, sensor_z_m: float = 0.4) -> DetectionResult:
        """People in an odom cloud (z above ground); NaN/inf rows and empty clouds are fine.

        Each accepted piece reports the share of its returns in a nearer thing's shadow
        (``hidden_frac``, from ``ShadowTest`` as the classical detector's) and its cells
        (``detection_cells``, twins' cells merged into the one kept), as the classical
        detector does, so the tracker and the costmap treat both detectors' output alike.
        """
        prop = self.classical.proposals(points, sensor, sensor_z_m)
        batch = piece_batch(prop.points, prop.pieces, prop.sensor_xy, prop.sensor_z_m, self.model.config)
        prob, centre = self.score(batch)
        accepted = np.flatnonzero(prob >= self.model.config.score_threshold).tolist()
        dets = [
            Detection(x=float(centre[i, 0]), y=float(centre[i, 1]), n_points=int(batch.count[i]),
                      height_m=float(batch.top[i]), width_m=float(batch.width[i]), score=float(prob[i]),
                      hidden_frac=float(batch.hidden[i]))
            for i in accepted
        ]
        return self.classical.result(prop, dets, accepted)  # the classical twin rule and cells


__all__ = ["FORMAT", "LearnedDetector", "PieceBatch", "PieceNet", "PointNetConfig", "load_checkpoint",
           "piece_batch", "predict", "sample_slots", "save_checkpoint"]
