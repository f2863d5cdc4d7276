"""Is a person-sized piece of a scan shaped like a person? Evidence from the width profile over height.

Why this test: street clutter (poles, bins, bollards, parking meters, sign posts, the
side of a box) has nearly the same cross-section from its foot to its top; a person does
not. The head is a third to a half as wide as the shoulders under it (a 0.15-0.21 m head
on 0.40-0.55 m of shoulders and arms, children and tall adults alike), and that step sits
at the top of the body whatever its height. So the test compares how densely the scan
samples the head band (the top 13 % of the piece) with the torso band under the shoulders
(60-80 % of its height).

Why densities and not widths: a sparse scan of a far body has two or three returns on the
head, whose spread says little. The count of returns does: the sensor samples a surface
uniformly in azimuth and elevation, so at one range the expected count in a band is
proportional to the band's width times its span in elevation. Given the returns in the two
bands, the share in the head band is binomial, with one probability if the object is as
wide at the top as below (clutter) and another if its head is ``head_width_ratio`` as wide
(a person). The log-likelihood ratio of the two is the evidence: near zero for a far,
sparse piece, large either way for a dense one, and it adds up over scans in the tracker
(``bt_companion.perception.track``), which is how a far pole and a far person are told apart
over a second or two rather than in one scan.

Where the evidence is void: the top of the piece above the field of view (the head is not
in the scan at all), and a piece in the shadow of something nearer that hides its upper
bands (the count there is what the occluder left, not what the body is).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

import numpy as np

# Bands as fractions of the piece's top (the highest return, the crown of a person in view).
HEAD_BAND = (0.89, 1.0)  # crown to just under the chin (0.87 of stature, Winter): the neck left out
TORSO_BAND = (0.60, 0.80)  # hips to under the shoulders (0.82): the widest part, arms included
# A nearer return casting its shadow above this share of the piece's top hides the bands.
SHADOW_FLOOR = TORSO_BAND[0]
_MIN_OCCLUDER_GAP_M = 0.3  # nearer by less than this: the same object (or the body's own arm)
_SHADOW_HALF_WIDTH_M = 0.04  # the shadow of one occluding return: about the beam spacing at a few metres
_SHADOW_SLACK_RAD = 0.02
_BINS = 720  # bearing bins of half a degree for the quick all-clear test


def wrap_pi(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi), by arithmetic (a complex exponential costs ten times as much)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def top_in_view(points: np.ndarray, sensor_xy: np.ndarray, sensor_z_m: float, fov_up_deg: float,
                top_margin_m: float) -> bool:
    """Whether the piece's highest return is its top, not the field of view's upper edge.

    Each return is checked at its own range: a return within ``top_margin_m`` of the
    edge there means the body may go on above it (a person close by shows no head).
    """
    rng = np.hypot(points[:, 0] - sensor_xy[0], points[:, 1] - sensor_xy[1])
    edge = sensor_z_m + rng * math.tan(math.radians(fov_up_deg))
    return bool(np.all(points[:, 2] < edge - top_margin_m))


def head_step_evidence(z: np.ndarray, range_m: float, sensor_z_m: float, head_width_ratio: tuple[float, float],
                       min_head_returns: float = 2.0, weights: np.ndarray | None = None) -> float:
    """Log-likelihood ratio 'a person' : 'uniform clutter' of a piece's heights ``z`` seen at ``range_m``.

    The caller checks that the top is in view (``top_in_view``). ``head_width_ratio`` is
    the person hypothesis: how wide the head is for the torso under it, between a frontal
    view (about a third) and a side view (a head is nearly as deep as a chest). The
    ratio is fitted to the counts within that range (the likelihood maximised over it),
    so a person seen from any side scores their own best view, and clutter, whose
    ratio is 1, scores by how far it lies above the range.

    0 (no say) where a person's head would get fewer than ``min_head_returns`` returns,
    as judged from the torso's count: there the highest return is as likely the neck or
    a shoulder as the crown, the bands sit too low, and a far person would look uniform.

    ``weights`` are raw returns per point where the cloud was thinned to one point a
    voxel: a thinned dense surface counts voxels, which grow with the surface's depth as
    well as its width (a head's hemisphere more than a torso's flank), so counts are
    taken before thinning.
    """
    if z.shape[0] == 0:
        return 0.0
    w = np.ones(z.shape[0]) if weights is None else weights
    return float(head_step_evidence_many(z, w, np.array([z.shape[0]]), np.array([range_m]), sensor_z_m,
                                         head_width_ratio, min_head_returns)[0])


def head_step_evidence_many(z: np.ndarray, weights: np.ndarray, sizes: np.ndarray, ranges_m: np.ndarray,
                            sensor_z_m: float, head_width_ratio: tuple[float, float],
                            min_head_returns: float = 2.0) -> np.ndarray:
    """``head_step_evidence`` of several pieces whose heights (and weights) lie end to end, ``sizes`` each.

    One pass for a scan's pieces: the band counts are segment sums, the rest is arithmetic
    on one value a piece. Every piece must be non-empty.
    """
    sizes = np.asarray(sizes, dtype=np.int64)
    k = sizes.shape[0]
    if k == 0:
        return np.zeros(0)
    if sizes.min() == 0:
        raise ValueError("head_step_evidence_many needs no empty piece")
    starts = np.concatenate(([0], np.cumsum(sizes)[:-1]))
    owner = np.repeat(np.arange(k), sizes)
    top = np.maximum.reduceat(z, starts)
    top_pt = top[owner]
    head = z >= HEAD_BAND[0] * top_pt
    torso = (z >= TORSO_BAND[0] * top_pt) & (z < TORSO_BAND[1] * top_pt)
    n_head = np.bincount(owner[head], weights=weights[head], minlength=k)
    n_torso = np.bincount(owner[torso], weights=weights[torso], minlength=k)
    rng = np.asarray(ranges_m, dtype=np.float64)

    def elevation(height: np.ndarray) -> np.ndarray:
        return np.arctan2(height - sensor_z_m, rng)

    span_head = elevation(top + 1e-9) - elevation(HEAD_BAND[0] * top)
    span_torso = elevation(TORSO_BAND[1] * top) - elevation(TORSO_BAND[0] * top)
    lo, hi = head_width_ratio
    out = np.zeros(k)
    say = (n_head + n_torso > 0) & (n_torso * hi * span_head / span_torso >= min_head_returns)
    if not say.any():
        return out
    n_h, n_t = n_head[say], n_torso[say]
    # the share of band returns in the head band, p = rho s / (rho s + 1) with s the span ratio;
    # its maximum-likelihood value is n_head / (n_head + n_torso), clipped to the person range
    s = span_head[say] / span_torso[say]
    p_clutter = s / (s + 1.0)
    p_person = np.minimum(np.maximum(n_h / (n_h + n_t), lo * s / (lo * s + 1.0)), hi * s / (hi * s + 1.0))
    out[say] = n_h * np.log(p_person / p_clutter) + n_t * np.log((1.0 - p_person) / (1.0 - p_clutter))
    return out


def tops_in_view(points: np.ndarray, sizes: np.ndarray, sensor_xy: np.ndarray, sensor_z_m: float,
                 fov_up_deg: float, top_margin_m: float) -> np.ndarray:
    """``top_in_view`` of several non-empty pieces whose points (N, >=3) lie end to end, ``sizes`` each."""
    sizes = np.asarray(sizes, dtype=np.int64)
    if sizes.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    starts = np.concatenate(([0], np.cumsum(sizes)[:-1]))
    rng = np.hypot(points[:, 0] - sensor_xy[0], points[:, 1] - sensor_xy[1])
    under = points[:, 2] < sensor_z_m + rng * math.tan(math.radians(fov_up_deg)) - top_margin_m
    return np.minimum.reduceat(under.astype(np.int8), starts).astype(bool)


class ShadowTest:
    """Which pieces lie in the shadow of nearer returns high enough to hide their upper bands.

    All band points are sorted by bearing once; each piece then looks only at the points
    inside its own bearing interval.
    """

    def __init__(self, points: np.ndarray, sensor_xy: np.ndarray, sensor_z_m: float) -> None:
        rel = points[:, :2] - sensor_xy
        bearing = np.arctan2(rel[:, 1], rel[:, 0])
        order = np.argsort(bearing)  # any order of equal bearings: every use is a set test
        self._bearing = bearing[order]
        self._range = np.hypot(rel[order, 0], rel[order, 1])
        self._z = points[order, 2]
        self._sensor_xy = sensor_xy
        self._sensor_z = sensor_z_m
        # the nearest return in each bearing bin: a piece with nothing nearer in its bins is clear
        edges = np.searchsorted(self._bearing, np.linspace(-math.pi, math.pi, _BINS + 1))
        self._bin_near = np.full(_BINS, np.inf)
        filled = edges[1:] > edges[:-1]
        if filled.any():
            self._bin_near[filled] = np.minimum.reduceat(self._range, edges[:-1][filled])

    def unshadowed(self, piece_xyz: np.ndarray) -> np.ndarray:
        """Mask of the piece's returns whose bearing no nearer return shadows above ``SHADOW_FLOOR``.

        Evidence is then read from the clear columns alone, head and torso band alike, so
        a person half hidden behind another still shows their head step on the visible half.
        """
        rel = piece_xyz[:, :2] - self._sensor_xy
        bearing = np.arctan2(rel[:, 1], rel[:, 0])
        rng = np.hypot(rel[:, 0], rel[:, 1])
        near, top = float(rng.min()), float(piece_xyz[:, 2].max())
        clear = np.ones(piece_xyz.shape[0], dtype=bool)
        centre = math.atan2(float(rel[:, 1].mean()), float(rel[:, 0].mean()))
        offset = wrap_pi(bearing - centre)  # unwrapped around the piece's centre
        lo, hi = centre + float(offset.min()), centre + float(offset.max())
        sel = self._window(lo - _SHADOW_SLACK_RAD, hi + _SHADOW_SLACK_RAD)
        if sel.size == 0 or self._bins_clear(lo - _SHADOW_SLACK_RAD, hi + _SHADOW_SLACK_RAD, near):
            return clear
        r_o, z_o = self._range[sel], self._z[sel]
        closer = r_o < near - _MIN_OCCLUDER_GAP_M
        # the ray over an occluder point reaches the piece's range at this height
        cast = self._sensor_z + (z_o - self._sensor_z) * (near / np.maximum(r_o, 1e-3))
        occluders = closer & (cast > SHADOW_FLOOR * top)
        if not occluders.any():
            return clear
        b_o = self._bearing[sel][occluders]
        half = np.arctan2(_SHADOW_HALF_WIDTH_M, r_o[occluders])  # each return stands for a beam's width
        gap = np.abs(wrap_pi(bearing[:, None] - b_o[None, :]))
        return ~np.any(gap < half[None, :], axis=1)

    def unshadowed_many(self, pieces: Sequence[np.ndarray]) -> list[np.ndarray]:
        """``unshadowed`` for every piece of a scan.

        Most pieces have nothing nearer in their bearing bins; that quick test is made for all
        of them at once, and only the others pay for the return-by-return one.
        """
        if not pieces:
            return []
        sizes = np.array([p.shape[0] for p in pieces], dtype=np.int64)
        starts = np.concatenate(([0], np.cumsum(sizes)[:-1]))
        cat = np.concatenate(pieces)
        rel_x, rel_y = cat[:, 0] - self._sensor_xy[0], cat[:, 1] - self._sensor_xy[1]
        bearing = np.arctan2(rel_y, rel_x)
        near = np.sqrt(np.minimum.reduceat(rel_x * rel_x + rel_y * rel_y, starts))
        centre = np.arctan2(np.add.reduceat(rel_y, starts), np.add.reduceat(rel_x, starts))
        offset = wrap_pi(bearing - np.repeat(centre, sizes))
        lo = centre + np.minimum.reduceat(offset, starts) - _SHADOW_SLACK_RAD
        hi = centre + np.maximum.reduceat(offset, starts) + _SHADOW_SLACK_RAD
        return [np.ones(piece.shape[0], dtype=bool) if self._bins_clear(float(a), float(b), float(r))
                else self.unshadowed(piece) for piece, a, b, r in zip(pieces, lo, hi, near, strict=True)]

    def _bins_clear(self, lo: float, hi: float, near: float) -> bool:
        """Whether no return in the bearing bins over [lo, hi] is nearer than ``near`` by the occluder gap."""
        width = 2.0 * math.pi / _BINS
        first, last = math.floor((lo + math.pi) / width), math.floor((hi + math.pi) / width)
        idx = np.arange(first, last + 1) % _BINS
        return bool(self._bin_near[idx].min() >= near - _MIN_OCCLUDER_GAP_M)

    def _window(self, lo: float, hi: float) -> np.ndarray:
        """Indices of points with bearing in [lo, hi] (radians, possibly beyond +-pi)."""
        b = self._bearing
        spans = []
        for shift in (-2 * math.pi, 0.0, 2 * math.pi):
            a, z = lo + shift, hi + shift
            if z < -math.pi or a > math.pi:
                continue
            spans.append(np.arange(np.searchsorted(b, a, "left"), np.searchsorted(b, z, "right")))
        return np.concatenate(spans) if spans else np.zeros(0, dtype=np.int64)


def logistic(llr: float) -> float:
    """Probability from log-odds, safe for large magnitudes."""
    if llr >= 0:
        return 1.0 / (1.0 + math.exp(-llr))
    e = math.exp(llr)
    return e / (1.0 + e)




class ScanMemory:
    """The last few scans' band returns, keyed by grid cell, to judge a static piece on all of them.

    One sparse scan of a far pole or a far standing person holds a dozen returns, too few
    for the head step. The sensor's pattern does not repeat, so the next scans fall
    between the earlier ones: a thing that stands still is sampled five times as densely
    by the last half second of scans (``memory_scans``). ``around`` gathers the remembered returns in the cells a
    piece covers now: for a static thing that is all of its past returns, for a walker
    only the last scan or two (it was elsewhere before), so nobody is smeared over a
    place they left. Counts add up over the scans, in the same proportion in every band.
    """

    def __init__(self, scans: int, cell_m: float) -> None:
        self.scans = scans
        self.cell_m = cell_m
        self._past: deque[tuple[np.ndarray, np.ndarray, np.ndarray]] = deque(maxlen=max(scans, 1))

    def reset(self) -> None:
        self._past.clear()

    def _keys(self, xy: np.ndarray) -> np.ndarray:
        return cell_keys(xy, self.cell_m)

    def add(self, points: np.ndarray, weights: np.ndarray | None = None) -> None:
        """Remember one scan's band returns (N, 3) in odom, with their raw-return weights."""
        if self.scans <= 0:
            return
        w = np.ones(points.shape[0]) if weights is None else weights
        keys = self._keys(points[:, :2])
        order = np.argsort(keys, kind="stable")
        self._past.append((keys[order], points.take(order, axis=0), w[order]))

    def around(self, piece: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The piece's returns (K, 3) and weights, with the remembered returns in its cells."""
        return self.around_many([piece], [weights])[0]

    def around_many(self, pieces: list[np.ndarray], weights: list[np.ndarray]
                    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """``around`` for every piece of a scan: one sorted lookup per remembered scan for all of them.

        Each piece's returns come first, then the remembered ones, oldest scan first.
        """
        if not self._past or not pieces:
            return list(zip(pieces, weights, strict=True))
        sizes = np.array([p.shape[0] for p in pieces], dtype=np.int64)
        if sizes.sum() == 0:
            return list(zip(pieces, weights, strict=True))
        point_owner = np.repeat(np.arange(len(pieces)), sizes)
        keys = self._keys(np.concatenate(pieces)[:, :2])
        order = np.lexsort((keys, point_owner))  # by piece, then by cell
        k_sorted, o_sorted = keys[order], point_owner[order]
        first = np.ones(k_sorted.shape[0], dtype=bool)
        first[1:] = (k_sorted[1:] != k_sorted[:-1]) | (o_sorted[1:] != o_sorted[:-1])
        want, owner = k_sorted[first], o_sorted[first]  # each piece's cells, once
        found_pts, found_w, found_who = [], [], []
        for past_keys, past_pts, past_w in self._past:
            lo = np.searchsorted(past_keys, want, "left")
            n = np.searchsorted(past_keys, want, "right") - lo
            total = int(n.sum())
            if total == 0:
                continue
            idx = np.repeat(lo - np.cumsum(n) + n, n) + np.arange(total)
            found_pts.append(past_pts.take(idx, axis=0))
            found_w.append(past_w[idx])
            found_who.append(np.repeat(owner, n))
        if not found_pts:
            return list(zip(pieces, weights, strict=True))
        who = np.concatenate(found_who)
        by_piece = np.argsort(who, kind="stable")  # stable: the scans stay in order within a piece
        cuts = np.cumsum(np.bincount(who, minlength=len(pieces)))[:-1]
        old_pts = np.split(np.concatenate(found_pts).take(by_piece, axis=0), cuts)
        old_w = np.split(np.concatenate(found_w)[by_piece], cuts)
        return [(np.concatenate([p, q]), np.concatenate([w, v]))
                for p, q, w, v in zip(pieces, old_pts, weights, old_w, strict=True)]


_KEY_STRIDE = 1 << 32  # cell (i, j) -> i * stride + j: odom cells never reach 2^31 of 0.1 m


def cell_keys(xy: np.ndarray, cell_m: float) -> np.ndarray:
    """One int64 key per point (N, 2) for its ``cell_m`` grid cell in odom, comparable across scans."""
    cells = np.floor(xy / cell_m).astype(np.int64)
    return cells[:, 0] * _KEY_STRIDE + cells[:, 1]


__all__ = ["HEAD_BAND", "TORSO_BAND", "ScanMemory", "ShadowTest", "cell_keys", "head_step_evidence",
           "head_step_evidence_many", "logistic", "top_in_view", "tops_in_view", "wrap_pi"]
