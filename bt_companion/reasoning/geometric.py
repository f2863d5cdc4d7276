"""The offline geometric reasoner: the default backend, answering both questions in milliseconds.

Group (``identify_group``): people are linked by :mod:`bt_companion.reasoning.grouping`'s
window-averaged pair cost (proxemic distance split along/across the heading, velocity
difference). Without a previous group, the companion group is seeded by who walks with the
robot: the tracks near it whose velocity matches the robot's, plus whoever is linked to them.
With a previous group, membership is kept with hysteresis:

- a member leaves when it is no longer linked to the part of the group that walks with the
  robot: linked means a pair cost over the last ``leave_window_s`` below ``leave_cost``
  (laxer than the link threshold) or, right now, closer than ``leave_distance_m`` to
  another member (so a member who starts walking a moment after the others, or stops to
  tie a shoe, is not dropped). If the group splits, the part that stays is the larger
  one, ties going to the one nearer the robot;
- but a member who *veers off* is leaving even while still near: over the last
  ``veer_window_s`` the pair has walked apart sideways, both walking, their velocity
  difference across their mean heading at least ``veer_lateral_mps`` at every sample and
  their distance grown by at least ``veer_separation_m``. Such a pair is not linked,
  whatever its distance or window cost (unless one of the two came within ``veer_dodge_m``
  of a non-member meanwhile: stepping round a passer-by is not leaving). Why: companions
  walk the same way; a formation change moves people along the heading (one goes ahead,
  one drops behind) or towards each other (into single file), and someone who stops (a
  shoe to tie) or starts late differs along the heading only, while a person who turns
  away opens a sideways gap to everyone, and keeping them until they are
  ``leave_distance_m`` away lets the robot follow them for seconds (the interaction space,
  and the robot's cell, stretch after the leaver);
- a newcomer joins only once it has walked with a member for ``join_overlap_s`` of the last
  ``membership_window_s`` with a pair cost below ``join_cost``, and now moves at the
  group's mean velocity (within ``join_velocity_mps``): someone passing by is close for a
  moment and with a different velocity, so their window-averaged cost stays high; someone
  overtaking keeps a velocity difference; and someone tangled up with one member while
  stepping round them (both slow down and veer) does not move like the group.

Cell (``select_cell``): every safe cell of the interaction space gets a cost, and the
cheapest wins (see :class:`CellParams` for the terms). Hard rules first: never an unsafe
cell, never between two members, never in the corridor in front of a walking group, and,
while another cell is admissible and ``path_lookahead_s`` > 0 (off by default), never a cell
that, carried along with the walking group, runs into an obstacle within ``path_lookahead_s``
(so the robot falls in behind the group before a narrow passage instead of losing its place
beside it inside). Then
soft terms: walk beside the group (lateral gap ``lateral_gap_m`` from the outermost member
on that side, abreast of the group centre), prefer the freer side (far from obstacles and
from non-members, including where they will be in a second or two, which is what makes the
robot yield to an approaching newcomer), and stay close to the previous slot. Hysteresis:
the previous slot is kept unless another cell is cheaper by ``switch_margin``, changing
sides costs ``side_switch_cost``, and while the previous slot is still admissible the new
cell is at most ``max_step_m`` from it; so the robot does not swing from one side to the
other, and moves in steps (it jumps only when its slot has become unsafe).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any, ClassVar

import numpy as np
from scipy.spatial import cKDTree

from bt_companion.errors import ConfigError
from bt_companion.model import Cell, Group, Scene
from bt_companion.reasoning.backends import ProfileInfo, ReasonerBackend
from bt_companion.reasoning.base import CellAnswer, GroupAnswer
from bt_companion.reasoning.grouping import (
    OnlinePartition,
    PartitionParams,
    cluster,
    pair_cost,
    pair_stats,
    resample,
)
from bt_companion.settings import setting
from bt_companion.space import InteractionSpace

BACKEND = "geometric"

#: The one parameter set scored by ``eval-groups`` on both ETH sequences: the defaults.
ETH_PARTITION = PartitionParams()


@dataclass(frozen=True)
class CompanionParams:
    """How the companion group is seeded and kept (see the module docstring).

    ``standing_distance_m`` replaces the partition's value for the companion group: a group
    waiting with the robot must stay a group, even though strangers standing near each other
    (at a tram stop, say) are not one. ``membership_window_s`` is the window over which a
    newcomer's walking with the group is judged; ``leave_window_s`` the shorter, recent one
    over which a member must still walk with the others, so that one who walks off is
    noticed within a second or two instead of being averaged away by the time before.
    ``veer_*``: when a pair counts as walking apart sideways (see the module docstring and
    :func:`veering_apart`); ``veer_window_s <= 0`` turns the rule off. ``veer_dodge_m``: a
    member who came this close to a non-member in that window may be stepping round them,
    and is not judged by the rule.
    """

    membership_window_s: float = 2.5
    leave_window_s: float = 1.5
    seed_radius_m: float = 3.0
    seed_velocity_mps: float = 0.6
    robot_moving_mps: float = 0.2
    join_cost: float = 1.0
    join_overlap_s: float = 2.0
    join_velocity_mps: float = 0.4
    leave_cost: float = 1.6
    leave_distance_m: float = 2.0
    standing_distance_m: float = 2.0
    veer_window_s: float = 1.0
    veer_lateral_mps: float = 0.35
    veer_separation_m: float = 0.3
    veer_dodge_m: float = 1.5


@dataclass(frozen=True)
class CellParams:
    """Weights and distances of the cell cost; every term is in "cost units" (see below).

    cost(c) = w_lateral (gap - lateral_gap_m)^2        beside the group, at a comfortable gap
            + w_longitudinal (u - u_centre)^2          abreast of the group, not ahead/behind
            + w_obstacle max(0, obstacle_margin_m - d_obs)^2     freer side, clear of obstacles
            + w_people max(0, people_margin_m - d_others)^2      yield to non-members (now and
                                                                  at +1 s, +2 s)
            + w_previous |c - previous slot|^2 + side_switch_cost [side changed]
            + w_robot |c - robot|                       (mild) the side the robot is already on
    and, while the previous slot is admissible, only cells within ``max_step_m`` of it.
    ``gap`` is the lateral distance past the outermost member on the cell's side (in the
    group's heading frame); for a group standing still (global frame) it is the distance to
    the nearest member. ``front_margin_m``: cells more than this ahead of the front member and
    within the group's lateral corridor (widened by ``corridor_margin_m``) are excluded when
    the group walks. Cells closer than ``predicted_clearance_m`` to where anyone will be in
    ``predict_s[0]`` seconds (constant velocity) are excluded too. ``between_angle_deg``: a
    cell that sees two members (closer than ``between_pair_max_m`` to each other) under an
    angle wider than this is between them.

    ``path_lookahead_s``: while the group walks, a cell that carried along with the group (at
    its mean velocity) comes within the space's obstacle clearance of an obstacle in this many
    seconds is excluded too, as long as some other cell stays admissible. Off (0) by default: at
    3 s it raised the VLM's steering on s2 from 0.80 to 0.84-0.85, but the offline reasoner
    then lagged behind the group after the passage (s2 seed 0: 5.25 s, over the lag rule). Why:
    in front of a narrow passage the cells beside the group run into its walls a few seconds
    later; a companion falls in behind *before* the passage rather than being squeezed out of
    its place in it, and a slot that will be gone by then is a poor answer for any reasoner
    whose answer takes seconds to come (the paper's VLMs take 0.7-3.9 s) or for a robot that
    needs a few seconds to change places (2-3 m from beside to behind the group). Only
    obstacles count: people move, and their next seconds are the ``predict_s`` terms.
    """

    lateral_gap_m: float = 1.0
    w_lateral: float = 4.0
    w_longitudinal: float = 1.0
    w_obstacle: float = 6.0
    obstacle_margin_m: float = 1.2
    w_people: float = 6.0
    people_margin_m: float = 1.6
    predict_s: tuple[float, ...] = (1.0, 2.0)
    predicted_clearance_m: float = 0.9
    w_previous: float = 0.5
    side_switch_cost: float = 2.0
    switch_margin: float = 0.5
    max_step_m: float = 1.0
    w_robot: float = 0.05
    front_margin_m: float = 0.25
    corridor_margin_m: float = 0.5
    between_angle_deg: float = 100.0
    between_pair_max_m: float = 4.0
    moving_speed_mps: float = 0.2
    path_lookahead_s: float = 0.0


def _checked_param(key: str, value: Any, default: Any) -> Any:
    """``value`` in the type of the parameter's default; finite numbers only (a profile is user input)."""
    def number(v: Any) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"geometric reasoner: parameter '{key}' must be a finite number, got {v!r}")
        return v
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"geometric reasoner: parameter '{key}' must be true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"geometric reasoner: parameter '{key}' must be an integer, got {value!r}")
        return value
    if isinstance(default, float):
        return float(number(value))
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"geometric reasoner: parameter '{key}' must be a list, got {value!r}")
        return tuple(number(v) if isinstance(d, (int, float)) else v for v, d in zip(value, default, strict=False))
    return value


def _params_from_kwargs(kwargs: dict[str, Any]) -> tuple[PartitionParams, CompanionParams, CellParams]:
    """Flat keyword options (a profile's ``params:``) dispatched to the three parameter sets."""
    groups: list[Any] = [ETH_PARTITION, CompanionParams(), CellParams()]
    names = [{f.name for f in fields(g)} for g in groups]
    per: list[dict[str, Any]] = [{}, {}, {}]
    for key, value in kwargs.items():
        hits = [k for k, n in enumerate(names) if key in n]
        if not hits:
            allowed = sorted(set().union(*names))
            raise ConfigError(f"geometric reasoner: unknown parameter '{key}' (allowed: {allowed})")
        default = getattr(groups[hits[0]], key)
        per_value = _checked_param(key, value, default)
        for k in hits:
            per[k][key] = per_value
    try:
        return tuple(replace(g, **p) for g, p in zip(groups, per, strict=True))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"geometric reasoner: bad parameter value ({exc})") from exc


class GeometricReasoner:
    """Reasoner protocol implementation without a model; deterministic and fast.

    Construct with flat keyword overrides of :class:`PartitionParams`, :class:`CompanionParams`
    and :class:`CellParams` fields (a profile's ``params:`` mapping), e.g.
    ``GeometricReasoner(leave_cost=1.8, switch_margin=0.8)``.
    """

    def __init__(self, name: str = BACKEND, **params: Any) -> None:
        self.name = name
        self.partition_params, self.companion, self.cell_params = _params_from_kwargs(params)
        # The last cell this reasoner answered and its offset from the group centroid in the
        # group's frame: the slot to keep when asked again with that cell as ``previous``.
        self._last: tuple[Cell, np.ndarray] | None = None
        self._online = OnlinePartition(self.partition_params)  # the scene partition's memory

    # --- partition ----------------------------------------------------------------
    def partition(self, scene: Scene) -> list[frozenset[int]]:
        """All tracks of the scene as disjoint groups (singletons included).

        Successive calls are one online sequence (:class:`~bt_companion.reasoning.grouping.OnlinePartition`):
        the answer to the last earlier scene is the ``previous`` partition whose pairs the
        hysteresis keeps linked more easily.
        """
        if not scene.tracks:
            return self._online(scene.t, [], None)
        return self._online(scene.t, [tr.id for tr in scene.tracks], pair_stats(scene, self.partition_params))

    # --- companion group ------------------------------------------------------------
    def _companion_partition(self, window_s: float) -> PartitionParams:
        return replace(
            self.partition_params, window_s=window_s, standing_distance_m=self.companion.standing_distance_m
        )

    def identify_group(self, scene: Scene, previous: Group | None) -> GroupAnswer:
        """The companion group: kept from ``previous`` with hysteresis, or seeded by the robot."""
        t0 = time.perf_counter()
        members, why = self._companion(scene, previous)
        latency = time.perf_counter() - t0
        if not members:
            return GroupAnswer(None, why, latency, self.name, scene.t, error=why)
        return GroupAnswer(Group(frozenset(members), scene.t), why, latency, self.name, scene.t)

    def _companion(self, scene: Scene, previous: Group | None) -> tuple[set[int], str]:
        if not scene.tracks:
            return set(), "no people are tracked"
        c = self.companion
        pp = self._companion_partition(c.membership_window_s)
        stats = pair_stats(scene, pp)
        cost = pair_cost(stats, pp)
        ids = [tr.id for tr in scene.tracks]
        index = {i: k for k, i in enumerate(ids)}
        live_prev = {i for i in (previous.members if previous else ()) if i in index}
        if not live_prev:
            return self._seed(scene, cost, ids, previous is not None)
        recent = self._companion_partition(c.leave_window_s)
        recent_cost = pair_cost(pair_stats(scene, recent), recent)
        kept = self._staying_part(scene, live_prev, recent_cost, index, c.leave_cost)
        left = live_prev - kept
        joined: set[int] = set()
        group_v = np.mean([scene.tracks[index[j]].velocity for j in kept], axis=0)
        for i in ids:
            if i in kept:
                continue
            k = index[i]
            if float(np.linalg.norm(scene.tracks[k].velocity - group_v)) >= c.join_velocity_mps:
                continue  # not (or not yet) moving with the group as a whole
            for j in kept:
                m = index[j]
                if cost[k, m] < c.join_cost and stats.overlap_s[k, m] + 1e-9 >= c.join_overlap_s:
                    joined.add(i)
                    break
        joined -= left  # someone who just walked off is not re-admitted in the same breath
        members = kept | joined
        parts = [f"kept {sorted(kept)}"]
        if left:
            parts.append(f"left {sorted(left)} (no longer walk with the group)")
        if joined:
            parts.append(f"joined {sorted(joined)} (walked with the group for >= {c.join_overlap_s:g} s)")
        lost = (previous.members if previous else frozenset()) - set(index)
        if lost:
            parts.append(f"not visible {sorted(lost)}")
        return members, "; ".join(parts)

    def _staying_part(
        self, scene: Scene, live: set[int], cost: np.ndarray, index: dict[int, int], leave_cost: float
    ) -> set[int]:
        """The part of the previous members that still walks together and with the robot."""
        order = sorted(live)
        rows = [index[i] for i in order]
        sub = cost[np.ix_(rows, rows)] / leave_cost  # below 1 = still linked, with hysteresis
        pos = np.array([scene.tracks[k].position for k in rows])
        close = np.linalg.norm(pos[:, None] - pos[None, :], axis=2) < self.companion.leave_distance_m
        sub = np.where(close, np.minimum(sub, 0.99), sub)
        apart = veering_apart(scene, rows, self.partition_params, self.companion)
        sub = np.where(apart, np.inf, sub)
        parts = [{order[k] for k in p} for p in cluster(sub, merge_mean_cost=2.01)]
        if len(parts) == 1:
            return parts[0]
        robot = scene.robot.position

        def key(p: set[int]) -> tuple[int, float]:
            d = min(float(np.linalg.norm(scene.track(i).position - robot)) for i in p)  # type: ignore[union-attr]
            return (-len(p), d)

        return min(parts, key=key)

    def _seed(self, scene: Scene, cost: np.ndarray, ids: list[int], had_previous: bool) -> tuple[set[int], str]:
        """Who walks with the robot: near it and, when it moves, at its velocity; plus their links."""
        c = self.companion
        robot = scene.robot
        rv = np.array(robot.world_velocity())
        moving = float(np.hypot(*rv)) >= c.robot_moving_mps
        seeds = []
        for k, tr in enumerate(scene.tracks):
            if float(np.linalg.norm(tr.position - robot.position)) > c.seed_radius_m:
                continue
            if moving and float(np.linalg.norm(tr.velocity - rv)) > c.seed_velocity_mps:
                continue
            seeds.append(k)
        prefix = "previous members not visible; " if had_previous else ""
        if not seeds:
            return set(), prefix + f"nobody walks with the robot within {c.seed_radius_m:g} m"
        parts = cluster(cost)
        members = {ids[k] for p in parts if set(p) & set(seeds) for k in p}
        return members, prefix + f"seeded by {sorted(ids[k] for k in seeds)} near the robot; group {sorted(members)}"

    # --- cell selection -------------------------------------------------------------
    def select_cell(
        self, scene: Scene, group: Group, space: InteractionSpace, previous: Cell | None
    ) -> CellAnswer:
        """The cheapest admissible cell (see :class:`CellParams`), with hysteresis on ``previous``."""
        t0 = time.perf_counter()
        slot = self._slot(space, previous)
        costs, why = cell_costs(scene, group, space, previous, self.cell_params, slot)
        if not np.isfinite(costs).any():
            return CellAnswer(None, why, time.perf_counter() - t0, self.name, scene.t, error=why)
        reach = ""
        if slot is not None and np.isfinite(costs[slot[0] - 1, slot[1] - 1]):
            # Smooth: while the previous slot is still admissible, move at most max_step_m.
            pu, pv = space.local_of_cell(*slot)
            loc = space.to_local(space.centres)
            far = np.hypot(loc[..., 0] - pu, loc[..., 1] - pv) > self.cell_params.max_step_m + 1e-9
            costs = np.where(far, np.inf, costs)
            reach = f" within {self.cell_params.max_step_m:g} m"
        r, c = np.unravel_index(int(np.argmin(costs)), costs.shape)
        best = (int(r) + 1, int(c) + 1)
        reason = f"cheapest admissible cell{reach} {best} (cost {costs[r, c]:.2f})"
        if slot is not None and np.isfinite(costs[slot[0] - 1, slot[1] - 1]):
            kept = costs[slot[0] - 1, slot[1] - 1]
            if kept <= costs[r, c] + self.cell_params.switch_margin:
                best = slot
                reason = f"kept previous slot {slot} (cost {kept:.2f}; best other {costs[r, c]:.2f})"
        cell = space.cell(*best)
        self._last = (cell, space.to_local(cell.position))
        return CellAnswer(cell, f"{why}; {reason}", time.perf_counter() - t0, self.name, scene.t)

    def _slot(self, space: InteractionSpace, previous: Cell | None) -> tuple[int, int] | None:
        """Where ``previous`` lies in the current grid, relative to the group.

        If ``previous`` is this reasoner's own last answer, its remembered offset from the
        group centroid (in the group's frame) is carried into the new grid, which stays right
        when the grid changes shape; any other cell (a VLM's) is taken by (row, col).
        """
        if previous is None:
            return None
        if self._last is not None and self._last[0] == previous:
            return space.index_of(space.to_odom(self._last[1]))
        return previous_slot(space, previous)


def veering_apart(scene: Scene, rows: list[int], pp: PartitionParams, c: CompanionParams) -> np.ndarray:
    """(n, n) True for the pairs of ``scene.tracks[rows]`` that walk apart sideways.

    Over the last ``c.veer_window_s`` (sampled as the pair costs are, velocities over
    ``pp.velocity_baseline_s``) both were walking (at least ``pp.standing_speed_mps``) at
    every sample, the component of their velocity difference across their mean heading was
    at least ``c.veer_lateral_mps`` at every sample (sustained, not one noisy estimate), and
    their distance grew by at least ``c.veer_separation_m`` (apart, not converging into
    single file or swapping sides). A pair without a track history over the whole window is
    never veering: there is no evidence. Nor is a pair one of whom came within
    ``c.veer_dodge_m`` of someone outside ``rows`` in the window: a sidestep round a
    passer-by looks the same for a second, and it is not leaving.
    """
    n = len(rows)
    out = np.zeros((n, n), dtype=bool)
    if n < 2 or c.veer_window_s <= 0:
        return out
    inside = set(rows)
    order = list(rows) + [k for k in range(len(scene.tracks)) if k not in inside]
    _, pos_all, vel_all, valid_all = resample(tuple(scene.tracks[k] for k in order), scene.t - c.veer_window_s,
                                              scene.t, pp.sample_period_s, pp.velocity_baseline_s)
    if pos_all.shape[1] < 2:
        return out
    pos, vel, valid = pos_all[:n], vel_all[:n], valid_all[:n]
    speed = np.linalg.norm(vel, axis=2)  # (n, K)
    ok = valid.all(axis=1) & (speed >= pp.standing_speed_mps).all(axis=1)
    if len(order) > n:  # who came near a non-member (where both were seen)
        gap = np.linalg.norm(pos[:, None] - pos_all[None, n:], axis=3)  # (n, others, K)
        seen = valid[:, None] & valid_all[None, n:]
        ok &= ~((gap < c.veer_dodge_m) & seen).any(axis=(1, 2))
    for a in range(n):
        for b in range(a + 1, n):
            if not (ok[a] and ok[b]):
                continue
            vm = vel[a] + vel[b]
            heading = vm / np.maximum(np.linalg.norm(vm, axis=1, keepdims=True), 1e-6)
            rel = vel[b] - vel[a]
            lateral = np.abs(rel[:, 0] * heading[:, 1] - rel[:, 1] * heading[:, 0])
            d = np.linalg.norm(pos[b] - pos[a], axis=1)
            if lateral.min() >= c.veer_lateral_mps and d[-1] - d[0] >= c.veer_separation_m:
                out[a, b] = out[b, a] = True
    return out


def previous_slot(space: InteractionSpace, previous: Cell | None) -> tuple[int, int] | None:
    """The previous answer's (row, col) if it is still in the grid.

    Why by index and not by odom position: the grid moves with the group, so the previous
    cell's odom centre is stale by the time of the next answer, while (row, col) in the
    heading frame is the same slot relative to the group.
    """
    if previous is None or not space.contains(previous.row, previous.col):
        return None
    return (previous.row, previous.col)


def _between_mask(centres: np.ndarray, members: np.ndarray, angle_deg: float, pair_max: float) -> np.ndarray:
    """(M, N) True where a cell sees two nearby members under an angle wider than ``angle_deg``."""
    mask = np.zeros(centres.shape[:2], dtype=bool)
    cos_max = math.cos(math.radians(angle_deg))
    for a in range(len(members)):
        for b in range(a + 1, len(members)):
            if np.linalg.norm(members[a] - members[b]) > pair_max:
                continue
            da = members[a] - centres
            db = members[b] - centres
            na = np.linalg.norm(da, axis=2)
            nb = np.linalg.norm(db, axis=2)
            cos = (da * db).sum(axis=2) / np.maximum(na * nb, 1e-9)
            mask |= cos < cos_max
    return mask


def cell_costs(
    scene: Scene,
    group: Group,
    space: InteractionSpace,
    previous: Cell | None,
    p: CellParams,
    slot: tuple[int, int] | None = None,
) -> tuple[np.ndarray, str]:
    """(M, N) cost of every cell (inf where excluded) and a one-line account of the exclusions.

    ``slot`` is the previous answer's (row, col) in this grid; by default ``previous``'s own.
    """
    members = [tr for tr in scene.tracks if tr.id in group.members]
    if not members:
        return np.full(space.unsafe.shape, np.inf), "no member of the group is visible"
    mpos = np.array([tr.position for tr in members])
    mvel = np.array([tr.velocity for tr in members])
    local_m = space.to_local(mpos)
    local_c = space.to_local(space.centres)
    u, v = local_c[..., 0], local_c[..., 1]
    walking = space.frame == "heading" and float(np.linalg.norm(mvel.mean(axis=0))) >= p.moving_speed_mps
    excluded = space.unsafe.copy()
    n_unsafe = int(excluded.sum())
    between = _between_mask(space.centres, mpos, p.between_angle_deg, p.between_pair_max_m)
    excluded |= between
    u_front = local_m[:, 0].max()
    v_right, v_left = local_m[:, 1].min(), local_m[:, 1].max()
    u_centre, v_centre = local_m[:, 0].mean(), local_m[:, 1].mean()
    ahead = np.zeros_like(excluded)
    if walking:
        corridor = (v >= v_right - p.corridor_margin_m) & (v <= v_left + p.corridor_margin_m)
        ahead = corridor & (u > u_front + p.front_margin_m)
        excluded |= ahead
    if walking:
        gap = np.where(v >= v_centre, v - v_left, v_right - v)
        lateral = p.w_lateral * (gap - p.lateral_gap_m) ** 2
        longitudinal = p.w_longitudinal * (u - u_centre) ** 2
    else:
        lateral = p.w_lateral * (space.member_distance - p.lateral_gap_m) ** 2
        longitudinal = np.zeros_like(lateral)
    obstacle = p.w_obstacle * np.clip(p.obstacle_margin_m - space.obstacle_distance, 0.0, None) ** 2
    others = [tr for tr in scene.tracks if tr.id not in group.members]
    people = np.zeros_like(lateral)
    if others:
        opos = np.array([tr.position for tr in others])
        ovel = np.array([tr.velocity for tr in others])
        pts = np.concatenate([opos] + [opos + ovel * dt for dt in p.predict_s])
        d = np.linalg.norm(space.centres[:, :, None, :] - pts[None, None], axis=3).min(axis=2)
        people = p.w_people * np.clip(p.people_margin_m - d, 0.0, None) ** 2
    # A cell someone is about to walk into (in predict_s[0] seconds, at constant velocity) is
    # not one to drive to, member or not.
    everyone = [tr for tr in scene.tracks]
    fut = np.array([tr.position + tr.velocity * p.predict_s[0] for tr in everyone]) if p.predict_s else None
    n_future = 0
    if fut is not None:
        df = np.linalg.norm(space.centres[:, :, None, :] - fut[None, None], axis=3).min(axis=2)
        soon = (df < p.predicted_clearance_m) & ~excluded
        n_future = int(soon.sum())
        excluded |= soon
    n_path = 0
    if walking and p.path_lookahead_s > 0:
        doomed = path_runs_into_obstacle(space, scene.obstacles, p.path_lookahead_s) & ~excluded
        if doomed.any() and not (excluded | doomed).all():  # never the last admissible cells
            n_path = int(doomed.sum())
            excluded |= doomed
    total = lateral + longitudinal + obstacle + people
    total = total + p.w_robot * np.linalg.norm(space.centres - scene.robot.position, axis=2)
    slot = slot if slot is not None else previous_slot(space, previous)
    if slot is not None:
        pu, pv = space.local_of_cell(*slot)
        total = total + p.w_previous * ((u - pu) ** 2 + (v - pv) ** 2)
        if walking:
            prev_left = pv >= v_centre
            total = total + p.side_switch_cost * ((v >= v_centre) != prev_left)
    total = np.where(excluded, np.inf, total)
    why = (
        f"{space.n_rows}x{space.n_cols} grid; excluded {n_unsafe} unsafe, {int(between.sum())} between members, "
        f"{int(ahead.sum())} ahead of the group, {n_future} about to be walked into, "
        f"{n_path} running into an obstacle within {p.path_lookahead_s:g} s"
    )
    return total, why


def path_runs_into_obstacle(space: InteractionSpace, obstacles: np.ndarray, horizon_s: float) -> np.ndarray:
    """(M, N) True where a cell, carried with the group at its mean velocity for up to
    ``horizon_s``, comes closer than the space's obstacle clearance to an obstacle point.

    The cell's path is sampled every half cell: with the default clearance (0.6 m) and cells
    (0.5 m) a point between two samples is missed only if it lies 0.587-0.6 m from the path.
    A group standing still (zero velocity) sweeps nothing. Cells already within the clearance
    now are True as well.
    """
    out = np.zeros(space.unsafe.shape, dtype=bool)
    pts = np.asarray(obstacles, dtype=float).reshape(-1, 2)
    v = np.asarray(space.velocity, dtype=float)
    speed = float(np.hypot(*v))
    if len(pts) == 0 or speed <= 0.0 or horizon_s <= 0.0:
        return out
    clearance = space.params.obstacle_clearance_m
    flat = space.centres.reshape(-1, 2)
    reach = v * horizon_s
    lo = np.minimum(flat.min(axis=0), flat.min(axis=0) + reach) - clearance
    hi = np.maximum(flat.max(axis=0), flat.max(axis=0) + reach) + clearance
    pts = pts[np.all((pts >= lo) & (pts <= hi), axis=1)]
    if len(pts) == 0:
        return out
    steps = max(1, math.ceil(speed * horizon_s / (space.params.delta_m / 2.0)))
    taus = np.linspace(0.0, horizon_s, steps + 1)
    swept = flat[:, None, :] + taus[None, :, None] * v[None, None, :]  # (C, S, 2)
    d, _ = cKDTree(pts).query(swept.reshape(-1, 2), k=1)
    hit = (np.asarray(d).reshape(len(flat), len(taus)) < clearance).any(axis=1)
    return np.asarray(hit, dtype=bool).reshape(space.unsafe.shape)


@dataclass(frozen=True)
class GeometricOptions:
    """A profile's options for ``backend: geometric``."""

    params: Mapping[str, Any] | None = setting(
        None, "overrides of PartitionParams, CompanionParams and CellParams fields (e.g. {leave_cost: 1.8})"
    )


class GeometricReasonerBackend(ReasonerBackend):
    """The offline geometric reasoner: proxemics and trajectories, deterministic, milliseconds."""

    Options: ClassVar[type] = GeometricOptions
    inline: ClassVar[bool] = True  # a few ms and deterministic: answered on the tick's thread

    def default_deadline_s(self, options: Any) -> float:
        return 1.0

    def default_period_s(self, options: Any) -> float:
        return 0.5

    def build(self, options: Any, profile: ProfileInfo) -> GeometricReasoner:
        return GeometricReasoner(**dict(options.params or {}))


__all__ = [
    "BACKEND",
    "ETH_PARTITION",
    "CellParams",
    "CompanionParams",
    "GeometricOptions",
    "GeometricReasoner",
    "GeometricReasonerBackend",
    "cell_costs",
    "veering_apart",
]
