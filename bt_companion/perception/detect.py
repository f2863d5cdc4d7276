"""The classical people detector: ground cut, grid clustering, splitting, person gates, shape evidence.

Why this design, for a 20k-point scan on two shared CPU cores:

* **Clustering on a 2D grid.** Points in the height band are binned into cells of
  ``cell_m`` and occupied cells are joined by 8-connectivity (``scipy.ndimage.label``).
  That is linear in the number of points and costs about a millisecond, where DBSCAN on
  20k points costs tens. Two cells touch when points are closer than about one cell, so
  ``cell_m`` plays the role of a cluster tolerance.
* **Splitting what is too big for one person.** People walking shoulder to shoulder
  (0.5 m apart with 0.45 m wide bodies) leave a gap of a few centimetres, which no
  tolerance separates reliably. A component wider than one person is therefore split at
  the peaks of its smoothed point density (peaks at least ``split_separation_m`` apart,
  refined by a few k-means steps), and every piece is gated on its own.
* **Gates that know the sensor.** The MID-360 mounted low sees -7..+52 degrees: a person
  closer than about a metre shows only the legs and hips, a person far away shows the
  whole body but few points. The height gate therefore asks for the top of the cluster
  to reach ``min(person_min_top_m, top of the field of view at that range - margin)``,
  not a fixed height; anything taller than a person, or wider, is an obstacle.
* **A centre the far side cannot bias.** The LiDAR sees only the near half of a body, so
  the centroid of the points lies in front of the body's centre, by 0.09 m (chest in
  view) to 0.15 m (flank in view). The centroid is pushed back along the ray by an
  amount that follows from an ellipse body model and the visible width (``centre``).
* **Walls are not rows of people.** Cells with a return above the tallest body (and
  their neighbours) are obstacles before clustering, which also cuts a person loose
  from a tall wall they stand at. A lower wall, or a stretch of one seen between
  people or far away where the beams are sparse, falls apart into person-sized pieces;
  a flat piece that lies on a straight run of other occupied cells at least
  ``wall_min_length_m`` long is a wall fragment (``line_support.LineSupport``): a body's visible
  arc is curved, and a row of people is deep.
* **Shape, not size alone, tells a person from clutter.** With bodies from 1.0 m
  (children) to 2.1 m tall, a sign pole, a bin, a bollard, a parking meter or a box
  face is as tall as somebody. Two tests tell them apart. A body's upper half is at
  most about a quarter as wide as it is tall (``person_width_per_height``): a bin, a
  pillar or a box face of a person's height is two or three times wider. And a head is
  narrower than the torso under it, where clutter is as wide at its top as below: the
  head-step evidence of ``bt_companion.perception.shape`` (read from the columns no
  nearer thing hides, on this scan and the last ``memory_scans`` in the same cells)
  gives each detection a probability, ``score``, and the tracker adds those up over
  time (``bt_companion.perception.track``). One scan of a far pole says little; a
  second of scans says a lot, and a person who stands still is still shaped like one.
  The memory relies on a scan pattern that does not repeat (the MID-360's); on a
  spinning LiDAR with fixed rings set ``memory_scans`` to 0, and expect the evidence to
  be weak where a head falls on one ring.
* **Cost.** One point per ``voxel_m`` voxel is kept (a person at a metre returns
  thousands; the shape test counts the returns each kept point stands for), the
  count/top/bottom gates run on all components at once, vectorised, and only the
  survivors get per-component work.

Everything not accepted as a person becomes the obstacle layer: one point per occupied
cell, in odom. A detection's own cells ride along in ``DetectionResult.detection_cells``:
the perception pipeline puts them back in the obstacle layer unless a reported track
stands on the detection.

The defaults are for real bodies: 1.0-2.1 m tall (``person_min_top_m``,
``person_max_top_m``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.cluster.vq import vq

from bt_companion.arrays import column_min, finite_rows_mask
from bt_companion.model import Pose2D
from bt_companion.perception.line_support import LineSupport
from bt_companion.perception.piece_stats import piece_stats
from bt_companion.perception.shape import ScanMemory, ShadowTest, head_step_evidence_many, logistic, tops_in_view
from bt_companion.perception.types import Detection, DetectionResult
from bt_companion.settings import check_settings, setting


@dataclass(frozen=True)
class Proposals:
    """The person-sized pieces of one scan, before anyone has judged their shape.

    ``points`` are the preprocessed band points in odom (z above ground), ``pieces`` index
    arrays into them, one a piece. The private fields let ``obstacle_layer`` rebuild the
    obstacle cells without the accepted pieces.
    """

    points: np.ndarray
    pieces: tuple[np.ndarray, ...]
    sensor_xy: np.ndarray
    sensor_z_m: float
    weights: np.ndarray | None = None  # raw returns per kept point (its voxel's count); None: one each
    _cells: np.ndarray | None = None
    _occupied: np.ndarray | None = None
    _origin: np.ndarray | None = None


@dataclass(frozen=True)
class DetectorConfig:
    """Parameters of the classical detector; every distance in metres, heights above ground."""

    min_range_m: float = setting(0.35, "closer returns are the robot itself", minimum=0.0)
    max_range_m: float = setting(12.0, "crop: beyond this people get too few points, walls look like them",
                                 minimum=1.0)
    ground: str = setting("band", "'band': z > ground_z_m; 'plane': fit the ground first", choices=("band", "plane"))
    ground_z_m: float = setting(0.12, "height band floor (above the fitted ground)")
    max_z_m: float = setting(3.0, "ignore points above (ceilings, branches)")
    cell_m: float = setting(0.1, "clustering cell = cluster tolerance", minimum=0.02, maximum=0.5)
    voxel_m: float = setting(0.05, "keep one point per voxel (0: keep all)", minimum=0.0)
    min_points: int = setting(8, "a person has at least this many returns", minimum=1)
    person_split_width_m: float = setting(0.62, "a cluster longer than this may be several people")
    person_max_width_m: float = setting(0.75, "one person's largest horizontal extent")
    person_max_width_near_m: float = setting(0.52, "... when the head is out of view (sim bodies: 0.45 m)")
    person_min_width_m: float = setting(0.05, "one person's smallest horizontal extent")
    person_width_per_height: float = setting(0.3, "a body's upper half is at most this wide per metre of height ...",
                                             above=0.0)
    person_width_slack_m: float = setting(0.1, "... plus this (swinging arms, range noise)", minimum=0.0)
    person_max_top_m: float = setting(2.15, "taller than this is not a person (bodies up to 2.1 m, 2 cm noise)",
                                      minimum=1.0, maximum=2.5)
    person_min_top_m: float = setting(0.95, "a fully visible person reaches this high (children from 1.0 m)")
    person_max_bottom_m: float = setting(0.9, "a person's cluster reaches down at least to here")
    person_min_span_m: float = setting(0.3, "vertical extent of a person's points")
    fov_up_deg: float = setting(52.0, "sensor's upper field-of-view limit")
    top_margin_m: float = setting(0.08, "slack under the field-of-view top in the height gate")
    split_separation_m: float = setting(0.4, "density peaks closer than this are one person")
    person_min_separation_m: float = setting(0.4, "two detections closer than this are one person (a split body)")
    split_smoothing_m: float = setting(0.08, "Gaussian sigma of the density used for splitting")
    body_half_width_m: float = setting(0.19, "body ellipse: half the shoulder-to-shoulder width (mean over height)")
    body_half_depth_m: float = setting(0.12, "body ellipse: half the chest-to-back depth")
    person_min_thickness_m: float = setting(0.012, "a body's visible arc is curved; a wall stretch is flat")
    wall_max_residual_m: float = setting(0.025, "a long component this close to a line is a wall (2 cm noise)")
    wall_min_length_m: float = setting(1.2, "a straight component at least this long is a wall")
    head_width_min: float = setting(0.3, "a person's head is at least this wide for the torso under it (frontal)",
                                    above=0.0, maximum=0.95)
    head_width_max: float = setting(0.8, "... and at most this wide (side on: a head is nearly as deep as a chest)",
                                    above=0.0, maximum=0.95)
    min_head_returns: float = setting(2.0, "shape evidence only where a head would get this many returns",
                                      minimum=0.0)
    memory_scans: int = setting(5, "past scans a static piece's shape is judged on as well (0: this scan only)",
                                minimum=0)
    min_person_score: float = setting(0.05, "pieces judged less likely a person than this are obstacles",
                                      minimum=0.0, maximum=0.5)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> DetectorConfig:
        """Build from a mapping, naming the offending key when one is unknown."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown detector parameter(s) {unknown}; known: {sorted(known)}")
        return replace(cls(), **values)

    def __post_init__(self) -> None:
        check_settings(self)
        if self.cell_m <= 0 or self.max_range_m <= self.min_range_m:
            raise ValueError("detector needs cell_m > 0 and max_range_m > min_range_m")
        if self.head_width_min > self.head_width_max:
            raise ValueError(f"detector head_width_min ({self.head_width_min}) must not exceed head_width_max "
                             f"({self.head_width_max})")


def finite_rows(points: np.ndarray) -> np.ndarray:
    """Rows of ``points`` (N, >=3) whose x, y and z are all finite."""
    pts = np.asarray(points)
    if pts.size == 0:
        return np.zeros((0, 3), dtype=np.float32)
    return pts[finite_rows_mask(pts, 3), :3]


def fit_ground_plane(points: np.ndarray, band_m: float = 0.3, iterations: int = 3) -> np.ndarray | None:
    """Least-squares ground plane z = a x + b y + c from points near z = 0, or None.

    Used with ``ground="plane"`` on a robot whose base pitches or whose floor slopes;
    iterations drop points farther than 5 cm from the previous fit (people's feet, kerbs).
    """
    cand = points[np.abs(points[:, 2]) < band_m]
    if cand.shape[0] < 50:
        return None
    coef = None
    for _ in range(iterations):
        a = np.c_[cand[:, 0], cand[:, 1], np.ones(cand.shape[0])]
        coef, *_ = np.linalg.lstsq(a, cand[:, 2], rcond=None)
        resid = np.abs(a @ coef - cand[:, 2])
        keep = resid < 0.05
        if keep.sum() < 50:
            break
        cand = cand[keep]
    return coef


def grid_cells(xy: np.ndarray, cell_m: float) -> np.ndarray:
    """One point per occupied ``cell_m`` cell (cell centres), for a compact obstacle layer."""
    if xy.shape[0] == 0:
        return np.zeros((0, 2))
    idx = np.floor(xy / cell_m).astype(np.int64)
    lo = column_min(idx)
    idx -= lo
    span = int(idx[:, 1].max()) + 1
    keys = np.unique(idx[:, 0] * span + idx[:, 1])  # 1-D keys: far cheaper than unique(axis=0)
    cells = np.stack([keys // span, keys % span], axis=1) + lo
    return (cells + 0.5) * cell_m


def _dilate3(mask: np.ndarray) -> np.ndarray:
    """3x3 binary dilation by shifted ORs (separable; cheaper than ndimage's generic one)."""
    rows = mask.copy()
    rows[1:] |= mask[:-1]
    rows[:-1] |= mask[1:]
    out = rows.copy()
    out[:, 1:] |= rows[:, :-1]
    out[:, :-1] |= rows[:, 1:]
    return out


def _pca2(xy: np.ndarray) -> tuple[np.ndarray, float, float, np.ndarray]:
    """Mean, major and minor standard deviation and major axis of 2D points (closed form)."""
    mean = xy.mean(axis=0)
    d = xy - mean
    n = max(xy.shape[0] - 1, 1)
    sxx, syy, sxy = float(d[:, 0] @ d[:, 0]) / n, float(d[:, 1] @ d[:, 1]) / n, float(d[:, 0] @ d[:, 1]) / n
    half_tr, det = 0.5 * (sxx + syy), sxx * syy - sxy * sxy
    root = math.sqrt(max(half_tr * half_tr - det, 0.0))
    big, small = half_tr + root, max(half_tr - root, 0.0)
    angle = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    return mean, math.sqrt(big), math.sqrt(small), np.array([math.cos(angle), math.sin(angle)])


class ClassicalDetector:
    """Grid-clustering people detector (see the module docstring for the why)."""

    name = "classical"

    def __init__(self, config: DetectorConfig | None = None) -> None:
        self.config = config or DetectorConfig()
        self.memory = ScanMemory(self.config.memory_scans, self.config.cell_m)

    def reset(self) -> None:
        """Forget the remembered scans (a new run, or the robot was carried elsewhere)."""
        self.memory.reset()

    # -- public --------------------------------------------------------------------
    def detect(self, points: np.ndarray, sensor: Pose2D, sensor_z_m: float = 0.4) -> DetectionResult:
        """Detect people in an odom cloud (z above ground); NaN/inf rows and empty clouds are fine."""
        props = self.proposals(points, sensor, sensor_z_m)
        cfg = self.config
        accepted: list[int] = []
        detections: list[Detection] = []
        gated = self._gate(props)
        clear_masks: list[np.ndarray] = []
        remembered: list[tuple[np.ndarray, np.ndarray]] = []
        if gated:
            shadows = ShadowTest(props.points, props.sensor_xy, props.sensor_z_m)
            weights = props.weights if props.weights is not None else np.ones(props.points.shape[0])
            clear_masks = shadows.unshadowed_many([props.points.take(props.pieces[i], axis=0) for i, _ in gated])
            clear_idx = [props.pieces[i][m] for (i, _), m in zip(gated, clear_masks, strict=True)]
            remembered = self.memory.around_many([props.points.take(c, axis=0) for c in clear_idx],
                                                 [weights[c] for c in clear_idx])
        llr = np.zeros(len(gated))
        sizes = np.array([clear.shape[0] for clear, _ in remembered], dtype=np.int64)
        judged = np.flatnonzero(sizes >= cfg.min_points)
        if judged.size:
            pts = np.concatenate([remembered[j][0] for j in judged])
            in_view = tops_in_view(pts, sizes[judged], props.sensor_xy, props.sensor_z_m, cfg.fov_up_deg,
                                   cfg.top_margin_m)
            judged, keep_pts = judged[in_view], np.repeat(in_view, sizes[judged])
            if judged.size:
                ranges = np.array([math.hypot(gated[j][1].x - props.sensor_xy[0], gated[j][1].y - props.sensor_xy[1])
                                   for j in judged])
                w = np.concatenate([remembered[j][1] for j in judged])
                llr[judged] = head_step_evidence_many(pts[keep_pts, 2], w, sizes[judged], ranges, props.sensor_z_m,
                                                      (cfg.head_width_min, cfg.head_width_max), cfg.min_head_returns)
        for (i, det), mask, evidence in zip(gated, clear_masks, llr.tolist(), strict=True):
            score = logistic(evidence)
            if score < cfg.min_person_score:
                continue  # plainly not shaped like a person: an obstacle
            detections.append(replace(det, score=score, hidden_frac=1.0 - float(mask.mean())))
            accepted.append(i)
        self.memory.add(props.points, props.weights)
        return self.result(props, detections, accepted)

    def result(self, proposals: Proposals, detections: Sequence[Detection], accepted: Sequence[int]
               ) -> DetectionResult:
        """The answer for a scan whose pieces ``accepted`` became ``detections`` (same order).

        Twins are merged (the smaller one's cells go with the detection kept), the accepted
        pieces' cells ride along with their detections and the rest is the obstacle layer.
        Both detectors end a scan here.
        """
        kept, owner = self.twins(detections)
        cells = self.pieces_cells(proposals, accepted)
        merged = tuple(np.concatenate([c for c, o in zip(cells, owner, strict=True) if o == k] or [np.zeros((0, 2))])
                       for k in range(len(kept)))
        return DetectionResult(detections=tuple(detections[k] for k in kept),
                               obstacles=self.obstacle_layer(proposals, accepted), detection_cells=merged)

    def proposals(self, points: np.ndarray, sensor: Pose2D, sensor_z_m: float = 0.4) -> Proposals:
        """Person-sized pieces of a scan that pass the permissive gates, for a classifier to judge.

        The gates here are the necessary ones (point count, bottom, top within the limits
        of a body, not part of a wall); what is left to decide is whether a piece is shaped
        like a person, which the classical gates and the learned detector do differently.
        """
        sxy = np.array([sensor.x, sensor.y], dtype=float)
        pts, weights = self._preprocess(points, sensor)
        if pts.shape[0] == 0:
            return Proposals(points=pts, pieces=(), sensor_xy=sxy, sensor_z_m=sensor_z_m, weights=weights)
        labels, n_comp, cells, occupied, origin = self._components(pts)
        order = np.argsort(labels, kind="stable")
        pts, cells, weights = pts.take(order, axis=0), cells.take(order, axis=0), weights[order]
        bounds = np.searchsorted(labels[order], np.arange(n_comp + 2))
        candidates: list[np.ndarray] = []
        for comp in self._candidate_components(pts, bounds, n_comp, sxy, sensor_z_m):
            start = bounds[comp]
            candidates.extend(piece + start for piece in self._pieces_of_component(pts[start:bounds[comp + 1]]))
        wall = LineSupport(occupied, origin, self.config.cell_m).continue_lines(
            [pts.take(c, axis=0)[:, :2] for c in candidates], [cells.take(c, axis=0) for c in candidates], sxy,
            self.config.wall_min_length_m)
        pieces = [c for c, w in zip(candidates, wall, strict=True) if not w]
        return Proposals(points=pts, pieces=tuple(pieces), sensor_xy=sxy, sensor_z_m=sensor_z_m, weights=weights,
                         _cells=cells, _occupied=occupied, _origin=origin)

    def obstacle_layer(self, proposals: Proposals, accepted: Sequence[int]) -> np.ndarray:
        """Every occupied cell that no accepted piece stands in, (K, 2) cell centres in odom."""
        if proposals._occupied is None or proposals._cells is None or proposals._origin is None:
            return np.zeros((0, 2))
        occupied = proposals._occupied.copy()
        if len(accepted):
            person_cells = proposals._cells.take(np.concatenate([proposals.pieces[i] for i in accepted]), axis=0)
            occupied[person_cells[:, 0], person_cells[:, 1]] = False
        return (np.argwhere(occupied) + proposals._origin + 0.5) * self.config.cell_m

    def suppress_twins(self, detections: Sequence[Detection]) -> tuple[Detection, ...]:
        """Drop the smaller of two detections closer than two bodies can stand.

        Splitting a partly hidden body can leave a sliver beside it; as a detection of its
        own it would feed a spurious track, or be taken by a hidden neighbour's track.
        """
        kept, _ = self.twins(detections)
        return tuple(detections[k] for k in kept)

    def twins(self, detections: Sequence[Detection]) -> tuple[list[int], list[int]]:
        """Indices of the detections kept (in input order), and for each detection the kept one it is part of.

        The larger detection (more returns) is kept first; ties go to the earlier one.
        """
        if not detections:
            return [], []
        xy = np.array([[d.x, d.y] for d in detections])
        dist = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
        apart = (dist >= self.config.person_min_separation_m).tolist()
        keep: list[int] = []
        for i in np.argsort([-d.n_points for d in detections], kind="stable").tolist():
            if all(apart[i][k] for k in keep):
                keep.append(i)
        keep.sort()
        owner = np.argmin(dist[:, keep], axis=1).tolist()
        return keep, owner

    def pieces_cells(self, proposals: Proposals, pieces: Sequence[int]) -> list[np.ndarray]:
        """The occupied cells (K, 2 cell centres in odom, in row-major order) of each of ``pieces``."""
        if proposals._cells is None or proposals._origin is None:
            return [np.zeros((0, 2)) for _ in pieces]
        if not len(pieces):
            return []
        idx = [proposals.pieces[i] for i in pieces]
        ij = proposals._cells.take(np.concatenate(idx), axis=0)
        owner = np.repeat(np.arange(len(idx)), [p.shape[0] for p in idx])
        order = np.lexsort((ij[:, 1], ij[:, 0], owner))  # by piece, then row, then column
        ij, owner = ij.take(order, axis=0), owner[order]
        first = np.ones(ij.shape[0], dtype=bool)
        first[1:] = (owner[1:] != owner[:-1]) | (ij[1:, 0] != ij[:-1, 0]) | (ij[1:, 1] != ij[:-1, 1])
        ij, owner = ij[first], owner[first]
        cells = (ij + proposals._origin + 0.5) * self.config.cell_m
        return np.split(cells, np.cumsum(np.bincount(owner, minlength=len(idx)))[:-1])

    def _candidate_components(self, pts: np.ndarray, bounds: np.ndarray, n_comp: int, sensor_xy: np.ndarray,
                              sensor_z_m: float) -> list[int]:
        """Labels of components that may hold a person; the others stay obstacles.

        The gates on count, top and bottom are necessary for every piece a component
        could be split into (a piece is never taller, lower or nearer than its
        component), so they are checked for all components at once, vectorised, and
        only the survivors pay for the per-component work.
        """
        cfg = self.config
        if n_comp == 0:
            return []
        starts = bounds[1:n_comp + 1]
        counts = np.diff(bounds[1:n_comp + 2])
        z = pts[:, 2]
        top = np.maximum.reduceat(z[bounds[1]:], starts - bounds[1])
        bottom = np.minimum.reduceat(z[bounds[1]:], starts - bounds[1])
        rx, ry = pts[bounds[1]:, 0] - sensor_xy[0], pts[bounds[1]:, 1] - sensor_xy[1]
        near = np.sqrt(np.minimum.reduceat(rx * rx + ry * ry, starts - bounds[1]))
        visible_top = sensor_z_m + near * math.tan(math.radians(cfg.fov_up_deg))
        ok = (
            (counts >= cfg.min_points)
            & (top >= np.minimum(cfg.person_min_top_m, visible_top - cfg.top_margin_m))
            & (bottom <= cfg.person_max_bottom_m)
        )
        return (np.flatnonzero(ok) + 1).tolist()

    def preprocess(self, points: np.ndarray, sensor: Pose2D) -> np.ndarray:
        """Finite points inside the range crop and the height band, z as height above ground.

        With ``voxel_m`` > 0 one point per voxel is kept: a person a metre away returns
        thousands of points that say no more about where they stand than a few hundred.
        """
        return self._preprocess(points, sensor)[0]

    def _preprocess(self, points: np.ndarray, sensor: Pose2D) -> tuple[np.ndarray, np.ndarray]:
        """``preprocess`` and, per kept point, how many returns its voxel held (the shape test counts those)."""
        cfg = self.config
        raw = np.asarray(points)
        if raw.ndim != 2 or raw.shape[1] < 3:
            raise ValueError(f"point cloud must be an (N, 3) array, got shape {raw.shape}")
        if raw.shape[0] == 0:
            return np.zeros((0, 3)), np.zeros(0)
        if cfg.ground == "plane":
            pts = finite_rows(raw).astype(np.float64)
            coef = fit_ground_plane(pts)
            if coef is not None:
                pts[:, 2] -= pts[:, 0] * coef[0] + pts[:, 1] * coef[1] + coef[2]
        else:
            pts = raw[:, :3]
        with np.errstate(invalid="ignore", over="ignore"):  # NaN compares False: the masks drop NaN/inf rows
            dx = pts[:, 0] - np.float32(sensor.x)
            dy = pts[:, 1] - np.float32(sensor.y)
            r2 = dx * dx + dy * dy
            keep = (
                (r2 >= cfg.min_range_m**2) & (r2 <= cfg.max_range_m**2)
                & (pts[:, 2] > cfg.ground_z_m) & (pts[:, 2] < cfg.max_z_m)
            )
        pts = pts.take(np.flatnonzero(keep), axis=0).astype(np.float64)  # take: 4x a boolean row index
        if cfg.voxel_m > 0 and pts.shape[0]:
            # one column at a time: numpy's strided (N, 3) loops cost several times as much
            cols = [np.floor(pts[:, j] / cfg.voxel_m).astype(np.int64) for j in range(3)]
            cols = [c - c.min() for c in cols]
            key = (cols[0] * (int(cols[1].max()) + 1) + cols[1]) * (int(cols[2].max()) + 1) + cols[2]
            o = np.argsort(key)  # unstable is fine: any point of a voxel may stand for it
            ks = key[o]
            first = np.ones(ks.shape[0], dtype=bool)
            first[1:] = ks[1:] != ks[:-1]
            starts = np.flatnonzero(first)
            counts = np.diff(np.append(starts, ks.shape[0])).astype(np.float64)
            return pts.take(o[first], axis=0), counts
        return pts, np.ones(pts.shape[0])

    # -- clustering ----------------------------------------------------------------
    def _components(self, pts: np.ndarray) -> tuple[np.ndarray, int, np.ndarray, np.ndarray, np.ndarray]:
        """Label every point with its 8-connected grid component (1..n); 0 for tall cells.

        Returns the labels, their number, each point's cell (N, 2), the occupancy grid and
        its origin (cell ``(i, j)`` spans ``(origin + (i, j)) * cell_m`` in odom).

        A cell holding a return above ``person_max_top_m`` belongs to something taller
        than a person (a wall, a pillar); it and its 8 neighbours go straight to the
        obstacle layer. That cuts a person standing at a wall loose from it, and keeps
        long walls out of the (costlier) splitting step.
        """
        cfg = self.config
        ci = np.floor(pts[:, 0] / cfg.cell_m).astype(np.int64)  # a column at a time: see arrays.py
        cj = np.floor(pts[:, 1] / cfg.cell_m).astype(np.int64)
        origin = np.array([ci.min(), cj.min()])
        ci -= origin[0]
        cj -= origin[1]
        shape = (int(ci.max()) + 1, int(cj.max()) + 1)
        occupied = np.zeros(shape, dtype=bool)
        occupied[ci, cj] = True
        grid = occupied.copy()
        tall_pts = pts[:, 2] > cfg.person_max_top_m
        if tall_pts.any():
            tall = np.zeros(shape, dtype=bool)
            tall[ci[tall_pts], cj[tall_pts]] = True
            grid &= ~_dilate3(tall)
        lab, n = ndimage.label(grid, structure=np.ones((3, 3), dtype=bool))
        return lab[ci, cj], int(n), np.stack([ci, cj], axis=1), occupied, origin

    def _pieces_of_component(self, pts: np.ndarray) -> list[np.ndarray]:
        """One component cut into person-sized pieces (indices into ``pts``); walls give none."""
        cfg = self.config
        if pts.shape[0] < cfg.min_points:
            return []
        xy = pts[:, :2]
        mean, _, minor, axis = _pca2(xy)
        along = (xy - mean) @ axis
        extent = float(along.max() - along.min())
        if extent <= cfg.person_split_width_m:
            pieces = [np.arange(pts.shape[0])]
        else:
            if extent >= cfg.wall_min_length_m and minor <= cfg.wall_max_residual_m:
                return []  # long and straight: a wall or a box side, never a row of bodies (which curve)
            pieces = self._split(xy, extent, axis)
        return [piece for piece in pieces if piece.shape[0] >= cfg.min_points]

    def _split(self, xy: np.ndarray, extent: float, axis: np.ndarray) -> list[np.ndarray]:
        """Split a too-wide component at the peaks of its smoothed 2D point density.

        Two people closer than ``split_separation_m`` (one passing the other) leave one
        peak; a component that is still too wide for one body is then cut in two along
        its major axis, so the tracker sees two detections and not one in between.
        """
        cfg = self.config
        fine = 0.05
        lo = xy.min(axis=0)
        fi = np.floor((xy[:, 0] - lo[0]) / fine).astype(np.int64)  # a column at a time: see arrays.py
        fj = np.floor((xy[:, 1] - lo[1]) / fine).astype(np.int64)
        shape = (int(fi.max()) + 1, int(fj.max()) + 1)
        hist = np.bincount(fi * shape[1] + fj, minlength=shape[0] * shape[1])
        smooth = ndimage.gaussian_filter(hist.reshape(shape).astype(np.float64), sigma=cfg.split_smoothing_m / fine,
                                         mode="constant")
        size = 2 * round(cfg.split_separation_m / 2 / fine) + 1
        flat = smooth.ravel()
        dense = np.flatnonzero(flat >= 0.1 * flat.max())  # peaks: local maxima among the dense cells
        peaks = dense[flat[dense] == ndimage.maximum_filter(smooth, size=size, mode="constant").ravel()[dense]]
        pidx = np.stack([peaks // shape[1], peaks % shape[1]], axis=1)
        values = flat[peaks]
        cand = lo + (pidx[np.argsort(-values)] + 0.5) * fine
        min_sep = 0.75 * cfg.split_separation_m
        near = np.hypot(cand[:, None, 0] - cand[None, :, 0], cand[:, None, 1] - cand[None, :, 1]) < min_sep
        keep = [True] * cand.shape[0]
        for i, row in enumerate(near.tolist()):  # strongest first; drop plateau twins and near-duplicates
            if keep[i]:
                for j in range(i + 1, len(row)):
                    if row[j]:
                        keep[j] = False
        centres = cand[np.array(keep, dtype=bool)]
        if centres.shape[0] <= 1:
            if extent > cfg.person_max_width_m * 1.6:
                return [np.arange(xy.shape[0])]  # far too big for two: leave it to the gates
            along = (xy - xy.mean(axis=0)) @ axis
            q1, q3 = np.quantile(along, [0.25, 0.75])
            centres = xy.mean(axis=0) + np.outer([q1, q3], axis)
        k = centres.shape[0]
        assign = np.zeros(xy.shape[0], dtype=np.int64)
        for _ in range(4):  # k-means refinement from the density seeds
            assign = vq(xy, centres, check_finite=False)[0]  # nearest centre, by brute force in C
            counts = np.bincount(assign, minlength=k)
            used = counts > 0
            for dim in range(2):
                sums = np.bincount(assign, weights=xy[:, dim], minlength=k)
                centres[used, dim] = sums[used] / counts[used]
        order = np.argsort(assign, kind="stable")
        cuts = np.searchsorted(assign[order], np.arange(1, k))
        return [part for part in np.split(order, cuts) if part.size]

    # -- gating and centre ---------------------------------------------------------
    def _gate(self, proposals: Proposals) -> list[tuple[int, Detection]]:
        """The pieces that are person-shaped, with their Detection (score: from the shape, in detect).

        Every gate is asked of all pieces at once (``piece_stats``): the count; the top and
        bottom; the top reaching a person's height or, close by, the field of view's top; the
        vertical extent; a curved, not flat, footprint; the width; and, with the top in view,
        the upper half's width for the height.
        """
        cfg = self.config
        if not proposals.pieces:
            return []
        st = piece_stats(proposals.points, proposals.pieces, proposals.sensor_xy, proposals.sensor_z_m,
                         cfg.fov_up_deg, cfg.top_margin_m)
        visible_top = proposals.sensor_z_m + st.near * math.tan(math.radians(cfg.fov_up_deg))
        # With the top of the body out of view, height tells a person from a pillar no more,
        # and only the width can: a body is at most shoulder-wide.
        max_width = np.where(st.top_in_view, cfg.person_max_width_m, cfg.person_max_width_near_m)
        # A body is about a quarter as wide as it is tall (children and tall adults alike);
        # a bin, a pillar or a box face of a person's height is two or three times wider.
        too_wide_above = st.top_in_view & (st.upper_count >= 2) & (
            st.upper_width > cfg.person_width_per_height * st.top + cfg.person_width_slack_m)
        ok = (
            (st.count >= cfg.min_points)
            & (st.top <= cfg.person_max_top_m) & (st.bottom <= cfg.person_max_bottom_m)
            & (st.top >= np.minimum(cfg.person_min_top_m, visible_top - cfg.top_margin_m))
            & (st.top - st.bottom >= np.minimum(cfg.person_min_span_m,
                                                visible_top - cfg.ground_z_m - cfg.top_margin_m))
            & (st.minor >= cfg.person_min_thickness_m)
            & (st.width <= max_width) & (st.width >= cfg.person_min_width_m)
            & ~too_wide_above
        )
        centres = self._centres(st.mean, st.half_across, proposals.sensor_xy)
        return [(int(i), Detection(x=float(centres[i, 0]), y=float(centres[i, 1]), n_points=int(st.count[i]),
                                   height_m=float(st.top[i]), width_m=float(st.width[i])))
                for i in np.flatnonzero(ok)]

    def centre(self, xy: np.ndarray, sensor_xy: np.ndarray, mean: np.ndarray | None = None) -> tuple[float, float]:
        """Body centre of one piece's footprint ``xy`` (see ``_centres``)."""
        mean = xy.mean(axis=0) if mean is None else mean
        ray = mean - sensor_xy
        u = ray / max(float(np.hypot(*ray)), 1e-12)
        lateral = (xy - mean) @ np.array([-u[1], u[0]])
        c = self._centres(mean[None, :], np.array([0.5 * float(lateral.max() - lateral.min())]), sensor_xy)
        return float(c[0, 0]), float(c[0, 1])

    def _centres(self, mean: np.ndarray, half_across: np.ndarray, sensor_xy: np.ndarray) -> np.ndarray:
        """Body centres (K, 2) from their visible sides: the centroids pushed back along the ray.

        A body is close to an ellipse (``body_half_width_m`` across the shoulders,
        ``body_half_depth_m`` chest to back). Seen from afar, the returns of an ellipse
        whose semi-axis along the ray is ``h`` have their centroid ``pi/4 * h`` in front of
        the centre. ``h`` follows from the visible half width ``w`` across the ray: the
        product of the two support widths of an ellipse seen along an axis is the product
        of its semi-axes, so ``h ~ half_width * half_depth / w`` (broad side in view:
        shallow; flank in view: deep), clipped to the body's semi-axes. A centroid at the
        sensor itself stays where it is.
        """
        cfg = self.config
        ray = mean - sensor_xy
        dist = np.hypot(ray[:, 0], ray[:, 1])
        u = ray / np.maximum(dist, 1e-12)[:, None]
        lo = min(cfg.body_half_depth_m, cfg.body_half_width_m)
        hi = max(cfg.body_half_depth_m, cfg.body_half_width_m)
        h = np.clip(cfg.body_half_width_m * cfg.body_half_depth_m / np.maximum(half_across, 1e-3), lo, hi)
        shift = np.where(dist < 1e-6, 0.0, (math.pi / 4.0) * h)
        return mean + shift[:, None] * u


__all__ = ["ClassicalDetector", "DetectorConfig", "Proposals", "finite_rows", "fit_ground_plane", "grid_cells"]
