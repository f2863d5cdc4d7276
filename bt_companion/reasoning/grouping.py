"""Partition people into groups by proxemic distance and trajectory similarity over a window.

Why these cues: people who walk together keep a personal-space distance to each other
(Hall's 0.45-1.2 m personal zone, rarely beyond ~2 m) *and* move with nearly the same
velocity for seconds at a time; strangers may come as close when they pass, but only for a
moment and with different velocities. Both cues are averaged over the window rather than
read at one instant, so a passer-by brushing past a group is not absorbed, while a
newcomer who keeps pace with the group is.

All tracks are resampled onto one time grid spanning the window (linear interpolation of
each history; no extrapolation), so tracks with different time stamps or lengths compare
only over the time both were seen. Pairs seen together for too short a time are not
linked. Linked pairs are then merged by single linkage with a guard: two clusters are only
merged if their *average* pair cost stays below the link threshold too, so a crowd of
independent walkers does not chain into one group.

Established groups then grow (:func:`grow`): a person (or a smaller cluster) joins a group
of two or more at a laxer link threshold that rises with the group's size. Why: larger
groups walk in looser formations (lines, V-shapes, a member a few steps ahead; Moussaid et
al., PLoS ONE 2010), so their outer members are further from their nearest companion than
the two people of a pair are from each other, while a pair itself must still meet the
strict threshold, which keeps strangers walking side by side in one stream apart.

Over a sequence of scenes the partition keeps its decisions with hysteresis: a pair that
was in one group in the previous partition has its cost lowered by the fraction
``hysteresis`` (see :func:`partition`'s ``previous``). Why: the window-averaged cost of a
real pair hovers around the threshold when one of them lags a step or the pair converges
after entering, so a memoryless decision flickers from one scene to the next; the previous
partition is only past data (the scene before), so this is still online inference.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bt_companion.model import Scene, Track


@dataclass(frozen=True)
class PartitionParams:
    """Tunable thresholds of :func:`partition`; one set serves the sim and ETH/UCY alike.

    How good they are, honestly (``benchmarks/fit_grouping.py``, G-MITRE F1 on the
    ``eval-groups`` windows): fitted on seq_eth and scored on seq_hotel, 0.95; fitted on
    seq_hotel and scored on seq_eth, 0.81 -- barely above the plain threshold detector's 0.81
    there. seq_hotel holds almost only tight pairs (median spacing 0.69 m; 16 windows with a
    triple, none larger), so nothing fitted on it alone learns seq_eth's looser and larger
    groups (median 1.20 m; groups of up to 6). The defaults are the seq_eth fit with growing
    from three people on; scored on the sequences they were chosen on (in-sample) they give
    0.89 / 0.95. ``window_s`` is the lookback over each track's history (20 s,
    never past the scene's time: the whole co-presence of most pairs, which tells companions
    from people who happen to walk alongside for a moment; the companion logic replaces it
    with its own short windows). People standing still are not linked by default
    (``standing_distance_m = 0``): in the annotations, strangers waiting near each other are
    not groups; the companion logic of the geometric reasoner sets its own value.

    The pair cost of two moving people is
    ``lon / longitudinal_scale_m + lat / lateral_scale_m + dv / velocity_scale_mps``: ``lon``
    and ``lat`` are the mean absolute offsets along and across the pair's mean heading, ``dv``
    the mean velocity difference, all over the pair's common time. Splitting the offset by
    heading is what separates companions (abreast: small ``lon``) from strangers in the same
    stream (one behind the other, same velocity). A pair is linked when the cost is below 1
    and the mean distance is below ``max_distance_m``; clusters merge while their mean pair
    cost stays below ``merge_mean_cost``. ``distance_std_scale_m`` (0 = off) adds, in the
    scene partition only (:func:`partition_cost`), the standard deviation of the pair's
    distance over their common time divided by it: companions keep their spacing, while
    strangers' spacing changes as they converge or pass, and over many seconds position
    noise averages out.

    Growing (see :func:`grow`): a cluster of ``k >= 2`` people absorbs a smaller cluster whose
    cheapest link to it is below ``min(grow_cost + grow_cost_per_member * (k - 2),
    grow_cost_max)`` and whose mean (capped) pair cost to it is below ``grow_mean_cost``;
    ``grow_cost <= 1`` with ``grow_cost_per_member = 0`` turns growing off. By default a pair
    does not grow (``grow_cost = 1``: its threshold is the strict one) and leniency starts at
    three people: in a crowd, two strangers who happen to keep pace are a pair, and a lax
    threshold from there chains the people around them into it (a synthetic crowd of 40
    independent walkers gave groups of 4 with growing from pairs, none larger than 2 without). Pairs of
    people who are both standing (mean speed below ``standing_speed_mps``) compare by
    distance only, against ``standing_distance_m``, because their velocities are noise.

    ``hysteresis`` (0 = off) is the fraction by which the cost of a pair grouped together in
    the previous partition is reduced (see :func:`partition`); it lets an established pair
    stay linked up to a cost of ``1 / (1 - hysteresis)`` while a new pair must still reach 1.
    """

    window_s: float = 20.0
    longitudinal_scale_m: float = 1.85
    lateral_scale_m: float = 2.2
    velocity_scale_mps: float = 1.4
    merge_mean_cost: float = 1.7
    max_distance_m: float = 3.0
    standing_speed_mps: float = 0.5
    standing_distance_m: float = 0.0
    min_overlap_s: float = 0.0
    sample_period_s: float = 0.2
    velocity_baseline_s: float = 0.8
    distance_std_scale_m: float = 1.8
    grow_cost: float = 1.0
    grow_cost_per_member: float = 0.2
    grow_cost_max: float = 1.8
    grow_mean_cost: float = 1.6
    hysteresis: float = 0.2


def _velocity_history(tr: Track, baseline_s: float = 0.8) -> np.ndarray:
    """(K, 2) velocities at the history's time stamps, or the track's own if it has no history.

    Differences are taken over about ``baseline_s`` (half before, half after each sample,
    clipped at the ends): at a tracker's 10 Hz, neighbouring samples are 0.1 s apart and
    their difference is mostly position noise (3 cm of noise is 0.4 m/s of velocity noise),
    while over 0.8 s it is the walk.
    """
    h = tr.history
    if len(h) >= 2:
        t = h[:, 0]
        if np.all(np.diff(t) > 0):
            hi = np.clip(np.searchsorted(t, t + baseline_s / 2, side="left"), 0, len(t) - 1)
            lo = np.clip(np.searchsorted(t, t - baseline_s / 2, side="right") - 1, 0, len(t) - 1)
            same = hi == lo
            hi = np.where(same, np.minimum(hi + 1, len(t) - 1), hi)
            lo = np.where(same & (hi == lo), np.maximum(lo - 1, 0), lo)
            return (h[hi, 1:3] - h[lo, 1:3]) / (t[hi] - t[lo])[:, None]
    return np.tile([tr.vx, tr.vy], (max(len(h), 1), 1))


def resample(
    tracks: tuple[Track, ...], t0: float, t1: float, period: float, velocity_baseline_s: float = 0.8
) -> tuple[np.ndarray, ...]:
    """Positions and velocities of all tracks on a common grid over [t0, t1].

    Returns ``(grid, pos, vel, valid)``: pos/vel are (N, K, 2), valid is (N, K) and marks the
    samples inside each track's observed time span. A track without history contributes its
    current position and velocity at the grid sample nearest its time stamp.
    """
    k = max(1, int(np.floor((t1 - t0) / period + 1e-9)) + 1)
    grid = t1 - period * np.arange(k)[::-1]
    n = len(tracks)
    pos = np.zeros((n, k, 2))
    vel = np.zeros((n, k, 2))
    valid = np.zeros((n, k), dtype=bool)
    for a, tr in enumerate(tracks):
        h = tr.history
        if len(h) == 0:
            h = np.array([[tr.t, tr.x, tr.y]])
        v = _velocity_history(tr, velocity_baseline_s) if len(tr.history) else np.array([[tr.vx, tr.vy]])
        keep = (h[:, 0] >= t0 - 1e-9) & (h[:, 0] <= t1 + 1e-9)
        h, v = h[keep], v[keep]
        if len(h) == 0:
            continue
        if len(h) == 1:
            j = int(np.argmin(np.abs(grid - h[0, 0])))
            pos[a, j], vel[a, j], valid[a, j] = h[0, 1:], v[0], True
            continue
        inside = (grid >= h[0, 0] - 1e-9) & (grid <= h[-1, 0] + 1e-9)
        if not inside.any():
            j = int(np.argmin(np.abs(grid - h[-1, 0])))
            inside[j] = True
        g = grid[inside]
        for c in range(2):
            pos[a, inside, c] = np.interp(g, h[:, 0], h[:, 1 + c])
            vel[a, inside, c] = np.interp(g, h[:, 0], v[:, c])
        valid[a, inside] = True
    return grid, pos, vel, valid


@dataclass(frozen=True)
class PairStats:
    """Pairwise window statistics, (N, N) arrays: overlap seconds, mean distance, mean offsets
    along and across the pair's mean heading, mean |dv|, mean speed of the pair, and the
    standard deviation of the distance."""

    overlap_s: np.ndarray
    distance: np.ndarray
    longitudinal: np.ndarray
    lateral: np.ndarray
    dvel: np.ndarray
    speed: np.ndarray
    distance_std: np.ndarray


def pair_stats(scene: Scene, params: PartitionParams) -> PairStats:
    """Mean distance and velocity difference of every pair over their common time in the window."""
    t1 = scene.t
    t0 = t1 - params.window_s
    _, pos, vel, valid = resample(scene.tracks, t0, t1, params.sample_period_s, params.velocity_baseline_s)
    both = valid[:, None, :] & valid[None, :, :]  # (N, N, K)
    cnt = both.sum(axis=2)
    safe = np.maximum(cnt, 1)
    rel = pos[None, :] - pos[:, None]  # (N, N, K, 2): j relative to i
    dist = np.linalg.norm(rel, axis=3)
    vm = 0.5 * (vel[:, None] + vel[None, :])
    heading = vm / np.maximum(np.linalg.norm(vm, axis=3, keepdims=True), 1e-6)
    lon = np.abs((rel * heading).sum(axis=3))
    lat = np.abs(rel[..., 0] * heading[..., 1] - rel[..., 1] * heading[..., 0])
    dv = np.linalg.norm(vel[:, None] - vel[None, :], axis=3)
    spd = np.linalg.norm(vel, axis=2)
    mspd = 0.5 * (spd[:, None, :] + spd[None, :, :])
    inf = np.where(cnt > 0, 0.0, np.inf)
    mean_d = (dist * both).sum(2) / safe
    var_d = np.clip((dist**2 * both).sum(2) / safe - mean_d**2, 0.0, None)
    return PairStats(
        overlap_s=(cnt - 1).clip(min=0) * params.sample_period_s,
        distance=mean_d + inf,
        longitudinal=(lon * both).sum(2) / safe + inf,
        lateral=(lat * both).sum(2) / safe + inf,
        dvel=(dv * both).sum(2) / safe + inf,
        speed=(mspd * both).sum(2) / safe + inf,
        distance_std=np.sqrt(var_d) + inf,
    )


def pair_cost(stats: PairStats, params: PartitionParams) -> np.ndarray:
    """(N, N) link cost; below 1 means "these two walk together". The diagonal is 0."""
    moving = (
        stats.longitudinal / params.longitudinal_scale_m
        + stats.lateral / params.lateral_scale_m
        + stats.dvel / params.velocity_scale_mps
    )
    moving = np.where(stats.distance <= params.max_distance_m, moving, np.inf)
    # standing_distance_m = 0 means "standing people are never linked".
    standing = np.full_like(stats.distance, np.inf)
    if params.standing_distance_m > 0:
        near = stats.distance <= params.standing_distance_m
        standing[near] = stats.distance[near] / params.standing_distance_m
    cost = np.where(stats.speed < params.standing_speed_mps, standing, moving)
    cost = np.where(stats.overlap_s + 1e-9 >= params.min_overlap_s, cost, np.inf)
    np.fill_diagonal(cost, 0.0)
    return cost


def partition_cost(stats: PairStats, params: PartitionParams) -> np.ndarray:
    """:func:`pair_cost` plus the spacing-stability term of the scene partition.

    Why only here: over the scene partition's long lookback (``window_s``, many seconds of
    co-presence) a steady spacing marks companions and a changing one marks people
    converging or passing. The companion logic of the geometric reasoner judges joining over
    a couple of seconds, during which a newcomer closing in on the group changes its spacing
    by definition; the term would only delay that, so it uses :func:`pair_cost` alone.
    """
    cost = pair_cost(stats, params)
    if params.distance_std_scale_m > 0:
        extra = np.where(np.isfinite(stats.distance_std), stats.distance_std, 0.0)
        cost = cost + extra / params.distance_std_scale_m
        np.fill_diagonal(cost, 0.0)
    return cost


def cluster(cost: np.ndarray, merge_mean_cost: float = 1.0) -> list[list[int]]:
    """Agglomerative merge of linked pairs (cost < 1), cheapest first, guarded by average linkage.

    Why not connected components: in a crowd, A-B and B-C can each be linked while A and C
    are strangers; requiring the mean cost between the two clusters to stay below
    ``merge_mean_cost`` stops that chain (pairs never linked count as cost 2 in the mean, so
    a long group can still grow along its links). Returns lists of row indices.
    """
    n = cost.shape[0]
    label = list(range(n))
    members: dict[int, list[int]] = {i: [i] for i in range(n)}
    iu, ju = np.triu_indices(n, k=1)
    c = cost[iu, ju]
    for e in np.argsort(c, kind="stable"):
        if not c[e] < 1.0:
            break
        a, b = label[iu[e]], label[ju[e]]
        if a == b:
            continue
        block = np.minimum(cost[np.ix_(members[a], members[b])], 2.0)
        if block.mean() >= merge_mean_cost:
            continue
        members[a].extend(members[b])
        for i in members.pop(b):
            label[i] = a
    return [sorted(m) for m in members.values()]


def grow_threshold(size: int, params: PartitionParams) -> float:
    """Link threshold for joining a group of ``size`` people (see :class:`PartitionParams`)."""
    return min(params.grow_cost + params.grow_cost_per_member * (size - 2), params.grow_cost_max)


def grow(cost: np.ndarray, parts: list[list[int]], params: PartitionParams) -> list[list[int]]:
    """Let groups of two or more absorb smaller clusters at a size-dependent, laxer threshold.

    Repeatedly takes the candidate whose cheapest link to a group undercuts that group's
    threshold (:func:`grow_threshold`) by the most, provided the mean pair cost between the
    two (unlinked pairs capped at 2, as in :func:`cluster`) stays below ``grow_mean_cost``
    so that one close neighbour cannot pull a whole stranger cluster in. Only a cluster no
    larger than the group can join it: two equally sized groups are peers, and if they belong
    together :func:`cluster` has already linked them at the strict threshold.
    """
    parts = [list(p) for p in parts]
    while True:
        best: tuple[float, int, int] | None = None
        for gi, grp in enumerate(parts):
            if len(grp) < 2:
                continue
            thr = grow_threshold(len(grp), params)
            if thr <= 1.0:
                continue
            for ci, cand in enumerate(parts):
                if ci == gi or len(cand) > len(grp):
                    continue
                block = cost[np.ix_(grp, cand)]
                margin = float(block.min()) - thr
                if margin >= 0 or np.minimum(block, 2.0).mean() >= params.grow_mean_cost:
                    continue
                if best is None or margin < best[0]:
                    best = (margin, gi, ci)
        if best is None:
            return [sorted(p) for p in parts]
        _, gi, ci = best
        parts[gi].extend(parts[ci])
        del parts[ci]


def apply_hysteresis(
    cost: np.ndarray, ids: list[int], previous: Sequence[frozenset[int]], hysteresis: float
) -> np.ndarray:
    """``cost`` with the pairs that shared a group of two or more in ``previous`` made cheaper.

    Their cost is multiplied by ``1 - hysteresis``; people absent from ``previous`` (new
    tracks) and former singletons are unaffected, and so is the diagonal.
    """
    if hysteresis <= 0 or not previous:
        return cost
    label = {i: k for k, grp in enumerate(previous) if len(grp) > 1 for i in grp}
    lab = np.array([label.get(i, -1 - j) for j, i in enumerate(ids)])
    same = lab[:, None] == lab[None, :]
    out = np.where(same, cost * (1.0 - hysteresis), cost)
    np.fill_diagonal(out, 0.0)
    return out


def partition(
    scene: Scene,
    params: PartitionParams | None = None,
    previous: Sequence[frozenset[int]] | None = None,
) -> list[frozenset[int]]:
    """All tracks of ``scene`` as disjoint groups (singletons included), by track ID.

    ``previous`` is the partition of an earlier scene of the same people (the caller's last
    answer, never a later one); with ``params.hysteresis > 0`` the pairs it grouped are kept
    linked more easily (see :func:`apply_hysteresis`).
    """
    params = params or PartitionParams()
    if not scene.tracks:
        return []
    return partition_from_stats(pair_stats(scene, params), [tr.id for tr in scene.tracks], params, previous)


def partition_from_stats(
    stats: PairStats, ids: list[int], params: PartitionParams, previous: Sequence[frozenset[int]] | None = None,
) -> list[frozenset[int]]:
    """:func:`partition` from pair statistics already computed (a fit reuses them for every parameter set)."""
    cost = partition_cost(stats, params)
    if previous is not None:
        cost = apply_hysteresis(cost, ids, previous, params.hysteresis)
    parts = grow(cost, cluster(cost, params.merge_mean_cost), params)
    return [frozenset(ids[i] for i in grp) for grp in parts]


class OnlinePartition:
    """Scene partitions of one online sequence, each with the memory (hysteresis) of the last answer.

    Why a class: the answer to the last earlier scene (at most the lookback ``window_s``
    before) is the ``previous`` partition of the next one, so the partitions of a sequence
    depend on the order they are asked in; a scene at the same time as the last one is
    answered from the same previous partition (asking twice gives the same answer), and a
    scene earlier than the last one (a new sequence) starts without memory. The geometric
    reasoner keeps one; ``benchmarks/fit_grouping.py`` keeps one per parameter set, over pair
    statistics it computed once.
    """

    def __init__(self, params: PartitionParams) -> None:
        self.params = params
        self._last: tuple[float, list[frozenset[int]] | None, list[frozenset[int]]] | None = None

    def __call__(self, t: float, ids: list[int], stats: PairStats | None) -> list[frozenset[int]]:
        """The partition of the scene at ``t`` of people ``ids`` (``stats``: their pair statistics; None if nobody)."""
        previous = None
        if self._last is not None:
            t_last, used, answer = self._last
            if t == t_last:
                previous = used
            elif 0.0 < t - t_last <= self.params.window_s:
                previous = answer
        parts = partition_from_stats(stats, ids, self.params, previous) if ids and stats is not None else []
        self._last = (t, previous, parts)
        return parts


#: The plain threshold detector's limits (issue 11): the floor any grouping method must beat.
THRESHOLD_DISTANCE_M = 2.0
THRESHOLD_DVEL_MPS = 0.5


def threshold_partition(
    scene: Scene, window_s: float, max_distance_m: float = THRESHOLD_DISTANCE_M,
    max_dvel_mps: float = THRESHOLD_DVEL_MPS,
) -> list[frozenset[int]]:
    """The plain threshold detector: mean distance <= 2 m and mean |dv| <= 0.5 m/s, connected components.

    Why it exists: it has no fitted parameter at all, so it is the honest baseline the shipped
    method is reported beside (``eval-groups``); a change that falls below it has learned the
    sequences it was tuned on, not how people walk. Means are over each pair's common time in
    the last ``window_s``.
    """
    if not scene.tracks:
        return []
    params = PartitionParams(window_s=window_s)
    stats = pair_stats(scene, params)
    linked = (stats.distance <= max_distance_m) & (stats.dvel <= max_dvel_mps)
    ids = [tr.id for tr in scene.tracks]
    label = list(range(len(ids)))

    def root(i: int) -> int:
        while label[i] != i:
            label[i] = label[label[i]]
            i = label[i]
        return i

    for i, j in zip(*np.nonzero(np.triu(linked, k=1)), strict=True):
        label[root(int(i))] = root(int(j))
    groups: dict[int, set[int]] = {}
    for k, pid in enumerate(ids):
        groups.setdefault(root(k), set()).add(pid)
    return [frozenset(g) for g in groups.values()]


def singletons_partition(scene: Scene) -> list[frozenset[int]]:
    """Everyone alone: the floor of G-MITRE (a correct singleton earns its link)."""
    return [frozenset({tr.id}) for tr in scene.tracks]
