"""Train the learned people detector (bt_companion/perception/learned.py) on simulated street scenes.

One command makes the shipped weights from nothing:

    .venv/bin/python benchmarks/train_detector.py

1. **Data.** Random scenes (``sim/training_scenes.py``: people of every size alone, in
   pairs and groups, walking and standing, among street clutter) are played in the
   simulator's LiDAR mode; every kept scan goes through the classical detector's proposals
   (``ClassicalDetector.proposals``) and each piece becomes a network input
   (``learned.piece_batch``). A piece is a person when its classical centre estimate is
   within ``--label-gate-m`` (0.35 m) of a true person, one to one, nearest pairs first;
   its regression target is the true centre in the piece's frame. Training scenes have
   seeds from 1,000,000, validation scenes from 2,000,000: disjoint from each other and
   from every evaluation seed. The featurised data is cached under ``--cache`` keyed by
   the seeds, the sizes and a hash of the code that makes it (sim/, perception/), so a
   changed detector or simulator makes new data and an unchanged one is reused.
2. **Training.** Adam, class-balanced binary cross-entropy on the person logit plus
   smooth-L1 on the centre offset of the positives (in units of ``offset_scale_m``);
   pieces are mirrored across the ray at random (a mirrored scene is as real) and jittered
   by 1 cm. A fixed number of epochs; the last model is saved (no selection on the
   validation set, so its figures stay held out).
3. **Validation,** every epoch, on the held-out scenes: piece-level precision/recall at
   the 0.5 threshold, and scan-level detection precision/recall (after twin suppression,
   people within ``--range-m`` of the sensor, matched at 0.5 m) with the mean centre error,
   beside the classical detector's on the same scans. Recall counts people with at least
   ``min_points`` returns (the ones a detector can see); recall over everyone present is
   printed too.

It prints a line per epoch, saves the checkpoint (``--out``, default the shipped
``bt_companion/perception/weights/pointnet_people.pt``) with the training facts in its
``meta``, and draws the loss and validation curves (``--plot``). ``--quick`` is a tiny run
into runs/ for trying the script.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import multiprocessing
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from bt_companion.perception.detect import ClassicalDetector, DetectorConfig
from bt_companion.perception.factory import default_weights_path
from bt_companion.perception.learned import (
    PieceBatch,
    PieceNet,
    PointNetConfig,
    piece_batch,
    predict,
    save_checkpoint,
)
from bt_companion.perception.metrics import gated_assignment
from bt_companion.perception.types import Detection

ROOT = Path(__file__).resolve().parent.parent
TRAIN_SEED = 1_000_000
VAL_SEED = 2_000_000
#: the sources whose change may change the data (the cache key hashes them): the simulator, perception,
#: the core modules both import (the folder's own files, not its subpackages), and this script (the labels)
DATA_SOURCES = ("sim/**/*.py", "bt_companion/perception/*.py", "bt_companion/*.py", "benchmarks/train_detector.py")
DATA_VERSION = 1


# ---------------------------------------------------------------------------------------------- labels


def match_nearest(a_xy: np.ndarray, b_xy: np.ndarray, gate_m: float) -> np.ndarray:
    """One-to-one match of points a to points b, nearest pairs first, within ``gate_m``.

    Returns for each a the index of its b, or -1. Greedy by distance (not a minimum-cost
    assignment): a piece is labelled by the person it is nearest to, as a person is by the
    piece nearest to them.
    """
    out = np.full(a_xy.shape[0], -1, dtype=np.int64)
    if a_xy.shape[0] == 0 or b_xy.shape[0] == 0:
        return out
    d = np.linalg.norm(a_xy[:, None, :] - b_xy[None, :, :], axis=2)
    ai, bi = np.nonzero(d <= gate_m)
    taken = np.zeros(b_xy.shape[0], dtype=bool)
    for k in np.argsort(d[ai, bi], kind="stable"):
        i, j = ai[k], bi[k]
        if out[i] < 0 and not taken[j]:
            out[i] = j
            taken[j] = True
    return out


def label_pieces(batch: PieceBatch, positions: np.ndarray, truth_xy: np.ndarray,
                 gate_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Labels (P,) in {0, 1} and centre targets (P, 2) in each piece's frame (zeros for negatives).

    ``positions`` (P, 2) are the pieces' classical centre estimates, which the labels match
    to the true centres ``truth_xy`` (M, 2).
    """
    match = match_nearest(positions, truth_xy, gate_m)
    pos = match >= 0
    target = np.zeros((len(batch), 2))
    if pos.any():
        target[pos] = batch.take(pos).to_piece(truth_xy[match[pos]])
    return pos.astype(np.float32), target.astype(np.float32)


def visible_people(points: np.ndarray, truth_xy: np.ndarray, min_points: int, radius_m: float = 0.35) -> np.ndarray:
    """Whether each true person has at least ``min_points`` band points within ``radius_m``: one a detector can see."""
    if truth_xy.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    if points.shape[0] == 0:
        return np.zeros(truth_xy.shape[0], dtype=bool)
    from scipy.spatial import cKDTree

    counts = np.array([len(ix) for ix in cKDTree(points[:, :2]).query_ball_point(truth_xy, radius_m)])
    return counts >= min_points


# ---------------------------------------------------------------------------------------------- data


@dataclass
class Dataset:
    """Pieces of many scans as flat arrays; ``scan`` says which scan each piece (truth, detection) is of."""

    points: np.ndarray  # (P, F, N) float32
    scalars: np.ndarray  # (P, S) float32
    label: np.ndarray  # (P,) float32
    target: np.ndarray  # (P, 2) float32, piece frame
    scan: np.ndarray  # (P,) int
    centroid: np.ndarray
    ray: np.ndarray
    count: np.ndarray
    top: np.ndarray
    width: np.ndarray
    hidden: np.ndarray
    sensor_xy: np.ndarray  # (S, 2)
    truth_xy: np.ndarray  # (T, 2)
    truth_scan: np.ndarray
    truth_visible: np.ndarray
    truth_height: np.ndarray
    classical_xy: np.ndarray  # (D, 2): the classical detector's detections, for comparison
    classical_scan: np.ndarray

    @property
    def scans(self) -> int:
        return int(self.sensor_xy.shape[0])

    def batch(self, rows: np.ndarray | slice) -> PieceBatch:
        return PieceBatch(self.points, self.scalars, self.centroid, self.ray, self.count, self.top, self.width,
                          self.hidden).take(rows)

    @staticmethod
    def concat(parts: Sequence[Dataset]) -> Dataset:
        """One dataset of ``parts``, scan numbers renumbered."""
        names = [f for f in Dataset.__dataclass_fields__]
        offset, out = 0, {n: [] for n in names}
        for part in parts:
            for n in names:
                value = getattr(part, n)
                out[n].append(value + offset if n in ("scan", "truth_scan", "classical_scan") else value)
            offset += part.scans
        return Dataset(**{n: np.concatenate(v) if v else np.zeros(0) for n, v in out.items()})


def scans_to_dataset(scans: Sequence, classical: ClassicalDetector, config: PointNetConfig,
                     label_gate_m: float) -> Dataset:
    """Proposals, features, labels and the classical detections of ``scans`` (training_scenes.SceneScan)."""
    parts: dict[str, list[np.ndarray]] = {n: [] for n in Dataset.__dataclass_fields__}
    for k, sc in enumerate(scans):
        prop = classical.proposals(sc.points, sc.sensor, sc.sensor_z_m)
        batch = piece_batch(prop.points, prop.pieces, prop.sensor_xy, prop.sensor_z_m, config)
        positions = np.array([classical.centre(prop.points[ix, :2], prop.sensor_xy) for ix in prop.pieces])
        label, target = label_pieces(batch, positions.reshape(-1, 2), sc.people_xy, label_gate_m)
        dets = classical.detect(sc.points, sc.sensor, sc.sensor_z_m).positions()
        for name, value in (("points", batch.points), ("scalars", batch.scalars), ("label", label),
                            ("target", target), ("centroid", batch.centroid), ("ray", batch.ray),
                            ("count", batch.count), ("top", batch.top), ("width", batch.width),
                            ("hidden", batch.hidden),
                            ("scan", np.full(len(batch), k)), ("sensor_xy", prop.sensor_xy[None, :]),
                            ("truth_xy", sc.people_xy.reshape(-1, 2)), ("truth_scan", np.full(len(sc.people_xy), k)),
                            ("truth_visible", visible_people(prop.points, sc.people_xy, classical.config.min_points)),
                            ("truth_height", sc.people_height_m.reshape(-1)),
                            ("classical_xy", dets), ("classical_scan", np.full(len(dets), k))):
            parts[name].append(value)
    return Dataset(**{n: np.concatenate(v) for n, v in parts.items()})


@dataclass(frozen=True)
class DataSpec:
    """Which scenes a dataset is made of, and how; everything its cache key depends on."""

    first_seed: int
    scenes: int
    scans_per_scene: int
    label_gate_m: float
    n_points: int
    fov_up_deg: float

    def key(self) -> str:
        h = hashlib.sha256(json.dumps([DATA_VERSION, asdict(self), asdict(DetectorConfig())]).encode())
        for pattern in DATA_SOURCES:
            for path in sorted(ROOT.glob(pattern)):
                h.update(path.relative_to(ROOT).as_posix().encode())
                h.update(path.read_bytes())
        return h.hexdigest()[:16]


def _scene_part(args: tuple[int, DataSpec]) -> Dataset:
    seed, spec = args
    torch.set_num_threads(1)
    from bt_companion.sim.training_scenes import harvest

    config = PointNetConfig(n_points=spec.n_points, fov_up_deg=spec.fov_up_deg)
    return scans_to_dataset(harvest(seed, scans=spec.scans_per_scene), ClassicalDetector(), config,
                            spec.label_gate_m)


def build_dataset(spec: DataSpec, workers: int = 1, cache: Path | None = None, label: str = "") -> Dataset:
    """The dataset of ``spec``: from the cache when there, else generated (on ``workers`` processes) and cached."""
    path = cache / f"{label or 'data'}_{spec.first_seed}_{spec.scenes}x{spec.scans_per_scene}_{spec.key()}.npz" \
        if cache is not None else None
    if path is not None and path.is_file():
        with np.load(path) as z:
            return Dataset(**{n: z[n] for n in Dataset.__dataclass_fields__})
    jobs = [(spec.first_seed + i, spec) for i in range(spec.scenes)]
    if workers > 1:
        with multiprocessing.get_context("fork").Pool(workers) as pool:
            parts = pool.map(_scene_part, jobs, chunksize=4)
    else:
        parts = [_scene_part(j) for j in jobs]
    data = Dataset.concat(parts)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, **asdict(data))
        tmp.replace(path)
    return data


# ---------------------------------------------------------------------------------------------- training


def loss_terms(model: PieceNet, points: torch.Tensor, scalars: torch.Tensor, label: torch.Tensor,
               target: torch.Tensor, pos_weight: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Class-balanced BCE on the logit, and smooth-L1 on the positives' offsets (in offset_scale_m units).

    ``pos_weight`` is negatives / positives of the training set, so each class weighs the
    same in the mean; the weights are normalised to average one over the batch.
    """
    out = model(points, scalars)
    w = torch.where(label > 0.5, torch.full_like(label, pos_weight), torch.ones_like(label))
    bce = (torch.nn.functional.binary_cross_entropy_with_logits(out[:, 0], label, reduction="none") * w).sum() / w.sum()
    pos = label > 0.5
    if bool(pos.any()):
        reg = torch.nn.functional.smooth_l1_loss(out[pos, 1:3], target[pos] / model.config.offset_scale_m)
    else:
        reg = out.new_zeros(())
    return bce, reg


def augment(points: torch.Tensor, target: torch.Tensor, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Mirror half the pieces across their ray (the across feature and target flip sign) and jitter by 1 cm."""
    flip = torch.rand(points.shape[0], generator=gen) < 0.5
    sign = torch.where(flip, -1.0, 1.0)
    points = points.clone()
    points[:, 1, :] *= sign[:, None]
    noise = torch.randn(points.shape[0], 2, points.shape[2], generator=gen) * 0.01
    points[:, 0:2, :] += noise
    points[:, 4, :] = torch.hypot(points[:, 0, :], points[:, 1, :])
    target = target.clone()
    target[:, 1] *= sign
    return points, target


def train_epoch(model: PieceNet, data: Dataset, opt: torch.optim.Optimizer, batch_size: int, pos_weight: float,
                gen: torch.Generator, reg_weight: float = 1.0, max_steps: int | None = None) -> float:
    """One pass over ``data`` in random batches; returns the mean loss."""
    model.train()
    n = data.points.shape[0]
    perm = torch.randperm(n, generator=gen).numpy()
    losses = []
    pts_all, sc_all = torch.from_numpy(data.points), torch.from_numpy(data.scalars)
    lab_all, tgt_all = torch.from_numpy(data.label), torch.from_numpy(data.target)
    for step, start in enumerate(range(0, n - 1, batch_size)):  # a batch of one cannot be batch-normalised
        if max_steps is not None and step >= max_steps:
            break
        rows = torch.from_numpy(perm[start:start + batch_size])
        if rows.shape[0] < 2:
            break
        points, target = augment(pts_all[rows], tgt_all[rows], gen)
        bce, reg = loss_terms(model, points, sc_all[rows], lab_all[rows], target, pos_weight)
        loss = bce + reg_weight * reg
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    model.eval()
    return float(np.mean(losses)) if losses else math.nan


def mean_loss(model: PieceNet, data: Dataset, pos_weight: float, reg_weight: float = 1.0, chunk: int = 4096) -> float:
    """The training loss on ``data`` without augmentation (eval mode), in chunks to bound the memory."""
    model.eval()
    w_sum = bce_sum = reg_sum = 0.0
    n_pos = 0
    with torch.no_grad():
        for start in range(0, data.points.shape[0], chunk):
            rows = slice(start, start + chunk)
            label = torch.from_numpy(data.label[rows])
            bce, reg = loss_terms(model, torch.from_numpy(data.points[rows]), torch.from_numpy(data.scalars[rows]),
                                  label, torch.from_numpy(data.target[rows]), pos_weight)
            w = float(torch.where(label > 0.5, pos_weight, 1.0).sum())
            k = int((label > 0.5).sum())
            w_sum, bce_sum = w_sum + w, bce_sum + float(bce) * w
            n_pos, reg_sum = n_pos + k, reg_sum + float(reg) * k
    return bce_sum / max(w_sum, 1e-12) + reg_weight * reg_sum / max(n_pos, 1)


def predict_all(model: PieceNet, data: Dataset, chunk: int = 4096) -> tuple[np.ndarray, np.ndarray]:
    """``learned.predict`` over all of ``data``, in chunks to bound the memory."""
    parts = [predict(model.eval(), data.batch(slice(s, s + chunk))) for s in range(0, data.points.shape[0], chunk)]
    if not parts:
        return np.zeros(0), np.zeros((0, 2))
    return np.concatenate([p for p, _ in parts]), np.concatenate([c for _, c in parts])


# ---------------------------------------------------------------------------------------------- evaluation


#: people's heights (m) the recall is broken down by: children, adults, tall adults
HEIGHT_BINS = {"1.0-1.5 m": (0.0, 1.5), "1.5-1.9 m": (1.5, 1.9), "1.9-2.1 m": (1.9, 9.0)}


@dataclass
class DetectionCounts:
    """Scan-level detection counts, pooled over scans."""

    detections: int = 0
    matched_detections: int = 0
    visible: int = 0
    matched_visible: int = 0
    present: int = 0
    matched_present: int = 0
    error_sum_m: float = 0.0

    def add(self, det_xy: np.ndarray, truth_xy: np.ndarray, visible: np.ndarray, sensor_xy: np.ndarray,
            range_m: float, gate_m: float) -> None:
        """Match one scan's detections to all its people (minimum cost, gated); count inside ``range_m``."""
        d_in = np.linalg.norm(det_xy - sensor_xy, axis=1) <= range_m
        t_in = np.linalg.norm(truth_xy - sensor_xy, axis=1) <= range_m
        det_hit = np.zeros(det_xy.shape[0], dtype=bool)
        truth_hit = np.zeros(truth_xy.shape[0], dtype=bool)
        for r, c, dist in gated_assignment(det_xy, truth_xy, gate_m):
            det_hit[r] = truth_hit[c] = True
            if t_in[c] and visible[c]:
                self.error_sum_m += dist
        self.detections += int(d_in.sum())
        self.matched_detections += int((d_in & det_hit).sum())
        self.visible += int((t_in & visible).sum())
        self.matched_visible += int((t_in & visible & truth_hit).sum())
        self.present += int(t_in.sum())
        self.matched_present += int((t_in & truth_hit).sum())

    def summary(self) -> dict[str, float]:
        def ratio(a: int, b: int) -> float:
            return a / b if b else math.nan

        return {"precision": ratio(self.matched_detections, self.detections),
                "recall": ratio(self.matched_visible, self.visible),
                "recall_all": ratio(self.matched_present, self.present),
                "centre_error_m": self.error_sum_m / self.matched_visible if self.matched_visible else math.nan}


def evaluate(model: PieceNet, data: Dataset, classical: ClassicalDetector, range_m: float = 8.0,
             gate_m: float = 0.5) -> dict[str, dict[str, float]]:
    """Piece-level and scan-level figures of ``model`` on ``data``, and the classical detector's scan-level ones."""
    prob, centre = predict_all(model, data)
    thr = model.config.score_threshold
    accepted = prob >= thr
    pos = data.label > 0.5
    tp = int((accepted & pos).sum())
    piece = {"precision": tp / max(int(accepted.sum()), 1), "recall": tp / max(int(pos.sum()), 1),
             "pieces": float(len(pos)), "positives": float(pos.sum())}
    learned, classic = DetectionCounts(), DetectionCounts()
    by_height = {name: DetectionCounts() for name in HEIGHT_BINS}
    piece_starts = np.searchsorted(data.scan, np.arange(data.scans + 1))
    truth_starts = np.searchsorted(data.truth_scan, np.arange(data.scans + 1))
    cls_starts = np.searchsorted(data.classical_scan, np.arange(data.scans + 1))
    for k in range(data.scans):
        rows = np.arange(piece_starts[k], piece_starts[k + 1])
        rows = rows[accepted[rows]]
        dets = [Detection(x=float(centre[i, 0]), y=float(centre[i, 1]), n_points=int(data.count[i]),
                          score=float(prob[i])) for i in rows]
        det_xy = np.array([[d.x, d.y] for d in classical.suppress_twins(dets)]).reshape(-1, 2)
        t = slice(truth_starts[k], truth_starts[k + 1])
        args = (data.truth_xy[t], data.truth_visible[t], data.sensor_xy[k], range_m, gate_m)
        learned.add(det_xy, *args)
        classic.add(data.classical_xy[cls_starts[k]:cls_starts[k + 1]], *args)
        height = data.truth_height[t]
        for name, (lo, hi) in HEIGHT_BINS.items():
            by_height[name].add(det_xy, data.truth_xy[t], data.truth_visible[t] & (height >= lo) & (height < hi),
                                data.sensor_xy[k], range_m, gate_m)
    return {"piece": piece, "learned": learned.summary(), "classical": classic.summary(),
            "learned_recall_by_height": {name: c.summary()["recall"] for name, c in by_height.items()}}


# ---------------------------------------------------------------------------------------------- main


def _plot(history: list[dict[str, float]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [h["epoch"] for h in history]
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    a.plot(ep, [h["train_loss"] for h in history], "o-", label="training (augmented, running)")
    a.plot(ep, [h["val_loss"] for h in history], "s-", label="validation (held-out scenes)")
    a.set_xlabel("epoch")
    a.set_ylabel("loss: balanced BCE + smooth-L1 offset")
    a.set_yscale("log")
    a.grid(alpha=0.3)
    a.legend()
    b.plot(ep, [h["val_precision"] for h in history], "o-", label="learned precision")
    b.plot(ep, [h["val_recall"] for h in history], "s-", label="learned recall")
    cp, cr = history[-1]["classical_precision"], history[-1]["classical_recall"]
    b.axhline(cp, color="C0", ls=":", label=f"classical precision ({cp:.3f})")
    b.axhline(cr, color="C1", ls=":", label=f"classical recall ({cr:.3f})")
    b.axhline(0.95, color="grey", lw=0.8)
    b.set_xlabel("epoch")
    b.set_ylabel("held-out scan-level detection")
    shown = [cp, cr, *[h["val_precision"] for h in history], *[h["val_recall"] for h in history]]
    lo = min([0.8, *[v for v in shown if math.isfinite(v)]])
    b.set_ylim(max(lo - 0.02, 0.0), 1.0)
    b.grid(alpha=0.3)
    b.legend(loc="lower right")
    fig.suptitle("learned people detector: training on simulated street scenes")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _fmt(d: dict[str, float]) -> str:
    return (f"P {d['precision']:.3f} R {d['recall']:.3f} (R all present {d['recall_all']:.3f}) "
            f"centre error {100 * d['centre_error_m']:.1f} cm")


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--train-scenes", type=int, default=800, help="training scenes (seeds from --train-seed)")
    p.add_argument("--val-scenes", type=int, default=150, help="validation scenes (seeds from --val-seed)")
    p.add_argument("--train-seed", type=int, default=TRAIN_SEED)
    p.add_argument("--val-seed", type=int, default=VAL_SEED)
    p.add_argument("--scans-per-scene", type=int, default=6)
    p.add_argument("--epochs", type=int, default=16)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument("--seed", type=int, default=0, help="torch seed: initial weights and batch order")
    p.add_argument("--n-points", type=int, default=PointNetConfig.n_points, help="points sampled per piece")
    p.add_argument("--label-gate-m", type=float, default=0.35, help="a piece within this of a person is one")
    p.add_argument("--range-m", type=float, default=8.0, help="validation counts people within this range")
    p.add_argument("--workers", type=int, default=None, help="data-generation processes (default: the CPUs)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads for training (default 1: on a shared CPU a second thread made steps 4-10x "
                        "slower, OpenMP waiting for descheduled workers)")
    p.add_argument("--cache", type=Path, default=ROOT / "runs" / "detector_data", help="featurised data cache")
    p.add_argument("--no-cache", action="store_true", help="generate the data afresh and do not store it")
    p.add_argument("--out", type=Path, default=None, help="checkpoint (default: the shipped weights file)")
    p.add_argument("--plot", type=Path, default=None, help="loss-curve PNG (default: beside the run's outputs)")
    p.add_argument("--quick", action="store_true", help="a tiny run (12+6 scenes, 3 epochs) into runs/")
    args = p.parse_args(argv)
    if args.quick:
        args.train_scenes, args.val_scenes, args.epochs = min(args.train_scenes, 12), min(args.val_scenes, 6), 3
        args.out = args.out or ROOT / "runs" / "detector_quick.pt"
    for name in ("train_scenes", "val_scenes", "scans_per_scene", "epochs", "batch_size", "n_points", "threads"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.batch_size < 2:
        p.error("--batch-size must be >= 2 (batch normalisation)")
    train = range(args.train_seed, args.train_seed + args.train_scenes)
    val = range(args.val_seed, args.val_seed + args.val_scenes)
    if min(train.start, val.start) < 1_000_000:
        p.error("training and validation seeds must be >= 1,000,000 (evaluations own the small seeds)")
    if train.start < val.stop and val.start < train.stop:
        p.error(f"training seeds {train.start}..{train.stop - 1} overlap validation seeds {val.start}..{val.stop - 1}")
    args.out = args.out or default_weights_path()
    args.plot = args.plot or (ROOT / "runs" / ("detector_quick.png" if args.quick else "detector_training.png"))
    return args


def main(argv: Sequence[str] | None = None) -> int:
    from bt_companion.commands import available_cpus

    args = parse_args(argv)
    cpus = available_cpus()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    config = PointNetConfig(n_points=args.n_points)
    cache = None if args.no_cache else args.cache
    workers = args.workers or cpus
    t0 = time.perf_counter()
    specs = {"train": DataSpec(args.train_seed, args.train_scenes, args.scans_per_scene, args.label_gate_m,
                               config.n_points, config.fov_up_deg),
             "val": DataSpec(args.val_seed, args.val_scenes, args.scans_per_scene, args.label_gate_m,
                             config.n_points, config.fov_up_deg)}
    data_key = specs["train"].key()  # the code the data came from, as it was when the run started
    data = {name: build_dataset(spec, workers, cache, name) for name, spec in specs.items()}
    t_data = time.perf_counter() - t0
    for name, d in data.items():
        print(f"{name}: {specs[name].scenes} scenes, {d.scans} scans, {d.points.shape[0]} pieces "
              f"({int(d.label.sum())} people), {d.truth_xy.shape[0]} people present in all", flush=True)
    print(f"data: {t_data:.0f} s (cache {cache if cache else 'off'})", flush=True)

    model = PieceNet(config)
    n_pos = float(data["train"].label.sum())
    pos_weight = (data["train"].label.shape[0] - n_pos) / max(n_pos, 1.0)
    opt = torch.optim.Adam(model.parameters(), lr=args.lr, weight_decay=1e-5)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=args.epochs)
    gen = torch.Generator().manual_seed(args.seed)
    classical = ClassicalDetector()
    history: list[dict[str, float]] = []
    t1 = time.perf_counter()
    for epoch in range(1, args.epochs + 1):
        train_loss = train_epoch(model, data["train"], opt, args.batch_size, pos_weight, gen)
        sched.step()
        val_loss = mean_loss(model, data["val"], pos_weight)
        ev = evaluate(model, data["val"], classical, range_m=args.range_m)
        history.append({"epoch": epoch, "train_loss": train_loss, "val_loss": val_loss,
                        "val_precision": ev["learned"]["precision"], "val_recall": ev["learned"]["recall"],
                        "classical_precision": ev["classical"]["precision"],
                        "classical_recall": ev["classical"]["recall"]})
        piece = ev["piece"]
        print(f"epoch {epoch:2d}: loss train {train_loss:.4f} val {val_loss:.4f} | pieces P {piece['precision']:.3f} "
              f"R {piece['recall']:.3f} | validation scans {_fmt(ev['learned'])} "
              f"| {time.perf_counter() - t1:.0f} s", flush=True)
    t_train = time.perf_counter() - t1
    final = {name: evaluate(model, d, classical, range_m=args.range_m) for name, d in data.items()}
    for name in ("val", "train"):
        tag = "held out" if name == "val" else "in-sample"
        print(f"{name} ({tag}): learned {_fmt(final[name]['learned'])}", flush=True)
        print(f"{name} ({tag}): classical {_fmt(final[name]['classical'])}", flush=True)
        heights = ", ".join(f"{k} {v:.3f}" for k, v in final[name]["learned_recall_by_height"].items())
        print(f"{name} ({tag}): learned recall by height: {heights}", flush=True)
    meta = {
        "trained_by": "benchmarks/train_detector.py",
        "train_seeds": [args.train_seed, args.train_seed + args.train_scenes - 1],
        "val_seeds": [args.val_seed, args.val_seed + args.val_scenes - 1],
        "scans_per_scene": args.scans_per_scene, "epochs": args.epochs, "batch_size": args.batch_size,
        "lr": args.lr, "seed": args.seed, "label_gate_m": args.label_gate_m,
        "train_pieces": int(data["train"].points.shape[0]), "val_pieces": int(data["val"].points.shape[0]),
        "val_detection": {k: round(float(v), 4) for k, v in final["val"]["learned"].items()},
        "val_recall_by_height": {k: round(float(v), 4) for k, v in final["val"]["learned_recall_by_height"].items()},
        "train_detection": {k: round(float(v), 4) for k, v in final["train"]["learned"].items()},
        "data_key": data_key,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    save_checkpoint(model, args.out, extra=meta)
    _plot(history, args.plot)
    print(f"saved {args.out} ({args.out.stat().st_size / 1024:.0f} KiB); plot {args.plot}", flush=True)
    print(f"time: data {t_data:.0f} s, training {t_train:.0f} s, total {time.perf_counter() - t0:.0f} s "
          f"on {cpus} CPUs (torch threads {torch.get_num_threads()}, load average {os.getloadavg()[0]:.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
