"""Cell-selection benchmark (``eval-cells``): generated scenes and a checker of the paper's criteria.

The paper scores a VLM's chosen position in 30 scenes (5-10 people, members leaving and
joining) as a success when it "lies in the valid region, interferes with no person or
obstacle, and keeps a smooth, socially appropriate formation", without saying precisely
what those mean. Here each is a rule (see :class:`Criteria` for the numbers):

1. **valid region**: the answer names a cell of the grid that the interaction space does
   not flag unsafe, and that cell is within ``accompany_max_m`` (2.5 m, the paper's lag
   threshold) of the nearest member: a position farther away is not accompanying anyone.
2. **no interference**: the cell centre is at least ``person_min_m`` from every person,
   member or not, both where they are and where they will be ``predict_s`` later at their
   current velocity, and at least ``obstacle_min_m`` from every obstacle point.
3. **smooth and socially appropriate**: not between two members (it sees no pair of
   members closer than ``between_pair_max_m`` under an angle of ``between_angle_deg`` or
   more); not in the corridor ahead of a walking group (more than ``front_max_m`` ahead of
   the front member, within the members' lateral span widened by ``corridor_margin_m``);
   and smooth: the group-relative position (in the group's heading frame, from its
   centroid) moves by at most ``max_jump_m`` from the previous answer of the same scene,
   unless the move was forced (the previous slot, carried along with the group, is now
   unsafe, outside the grid or fails criterion 2) or the membership changed within the
   last ``change_grace_s``.

The checker reads the true state (positions, velocities) rather than the reasoner's
inputs, and its thresholds are its own objects (:class:`Criteria`), not read from the
reasoner. But criterion 3's rules are the geometric reasoner's hard constraints too
("between members", "ahead of the group", its corridor margin of 0.5 m), with the
reasoner's versions stricter, so the geometric backend meets them largely by
construction: its 100 % says the reasoner obeys the rules it was written with, and the
checker is the independent yardstick for VLM backends, which were not. Random safe cells
score about 43 % and a fixed beside-the-group cell about 70 %, so the rules do discriminate.

Scenes are generated, not recorded: a group of 2-7 walks (abreast, in two rows, or a
line), with 5-12 people in all; a third of the scenes have a member leaving, a third a
newcomer joining, and every scene has passers-by (oncoming or crossing) and 1-4 obstacles
beside the path (on either side, close enough to make that side unsafe while the group
passes). The robot starts beside the group on a random side and, between answers (every 0.5 s),
moves towards the last chosen cell at up to 1.6 m/s, so each answer sees the
consequence of the one before.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from bt_companion.model import Cell, Group, RobotState, Scene, Track
from bt_companion.reasoning.base import CellAnswer
from bt_companion.space import InteractionSpace, SpaceParams, build_space

DT = 0.1


# --------------------------------------------------------------------------------------
# scene generation
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class GeneratedScene:
    """One generated scene: true trajectories of everyone, obstacles and the group's history.

    ``pos``/``vel`` are (P, T, 2) over times ``times``; ``present`` is (P, T) (people appear
    and vanish). ``members_at(t)`` gives the true companion group at time t.
    """

    index: int
    kind: str  # "steady" | "leave" | "join"
    ids: tuple[int, ...]
    times: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    present: np.ndarray
    obstacles: np.ndarray
    base_members: frozenset[int]
    event_id: int | None
    event_t: float | None
    robot_start: tuple[float, float, float]
    query_times: tuple[float, ...]

    def members_at(self, t: float) -> frozenset[int]:
        if self.event_id is None or self.event_t is None or t < self.event_t:
            return self.base_members
        if self.kind == "leave":
            return self.base_members - {self.event_id}
        if self.kind == "join":
            return self.base_members | {self.event_id}
        return self.base_members

    @property
    def n_people(self) -> int:
        return len(self.ids)


def _rot(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def _formation(k: int, rng: np.random.Generator) -> np.ndarray:
    """(k, 2) offsets (forward, left) of a walking group around its centre."""
    style = rng.choice(["abreast", "rows", "line"]) if k >= 3 else "abreast"
    gap = rng.uniform(0.7, 0.9)
    if style == "abreast" or k <= 2:
        pts = [(0.0, (i - (k - 1) / 2) * gap) for i in range(k)]
    elif style == "rows":
        front = (k + 1) // 2
        back = k - front
        pts = [(0.45, (i - (front - 1) / 2) * gap) for i in range(front)]
        pts += [(-0.45, (i - (back - 1) / 2) * gap) for i in range(back)]
    else:  # two abreast leading, the rest in a short line behind
        pts = [(0.0, -gap / 2), (0.0, gap / 2)] + [(-0.8 * (i + 1), 0.0) for i in range(k - 2)]
    arr = np.array(pts, dtype=float)
    arr += rng.normal(0.0, 0.05, arr.shape)
    return arr - arr.mean(axis=0)


def _box_points(center: np.ndarray, size: tuple[float, float], yaw: float, step: float = 0.1) -> np.ndarray:
    """Points on the outline of a box (what a 2-D LiDAR layer sees of it)."""
    lx, ly = size[0] / 2, size[1] / 2
    corners = np.array([[-lx, -ly], [lx, -ly], [lx, ly], [-lx, ly], [-lx, -ly]])
    pts = []
    for a, b in itertools.pairwise(corners):
        n = max(2, int(np.linalg.norm(b - a) / step) + 1)
        pts.append(np.linspace(a, b, n, endpoint=False))
    return np.concatenate(pts) @ _rot(yaw).T + center


def _circle_points(center: np.ndarray, radius: float, step: float = 0.1) -> np.ndarray:
    n = max(8, int(2 * math.pi * radius / step))
    a = np.linspace(0, 2 * math.pi, n, endpoint=False)
    return center + radius * np.column_stack([np.cos(a), np.sin(a)])


def generate_scene(index: int, seed: int = 0, duration_s: float = 12.0) -> GeneratedScene:
    """Scene ``index`` of the benchmark (deterministic in ``index`` and ``seed``)."""
    rng = np.random.default_rng([seed, index])
    kind = ("steady", "leave", "join")[index % 3]
    n_total = int(5 + (index * 7) % 8)  # 5..12, spread over the indices
    k = int(rng.integers(2, min(7, n_total - 1 - (kind == "join")) + 1))
    if kind == "leave":
        k = max(k, 3)
    times = np.arange(0.0, duration_s + 1e-9, DT)
    nt = len(times)
    yaw0 = rng.uniform(-math.pi, math.pi)
    omega = rng.uniform(-0.04, 0.04)
    speed = rng.uniform(0.9, 1.3)
    yaw_t = yaw0 + omega * times
    dirs = np.column_stack([np.cos(yaw_t), np.sin(yaw_t)])
    centre = np.cumsum(dirs * speed * DT, axis=0) - dirs[0] * speed * DT
    form = _formation(k, rng)
    people_pos: list[np.ndarray] = []
    present: list[np.ndarray] = []
    for off in form:
        sway = rng.normal(0, 0.03, (nt, 2)).cumsum(axis=0) * 0.2
        p = centre + np.einsum("tij,j->ti", np.stack([_rot(y) for y in yaw_t]), off) + sway
        people_pos.append(p)
        present.append(np.ones(nt, dtype=bool))
    members = frozenset(range(1, k + 1))
    event_id: int | None = None
    event_t: float | None = None
    if kind == "leave":
        # The outermost member on a random side turns away and walks off faster.
        side = rng.choice([-1, 1])
        who = int(np.argmax(side * form[:, 1]))
        t_leave = rng.uniform(4.0, 6.0)
        turn = side * rng.uniform(math.radians(45), math.radians(80))
        p = people_pos[who].copy()
        i0 = int(t_leave / DT)
        v_dir = yaw_t[i0] + turn
        vleave = rng.uniform(1.3, 1.6)
        for i in range(i0 + 1, nt):
            a = min(1.0, (i - i0) * DT / 1.0)  # turn over one second
            y = yaw_t[i] + a * turn if a < 1.0 else v_dir
            p[i] = p[i - 1] + vleave * DT * np.array([math.cos(y), math.sin(y)])
        people_pos[who] = p
        event_id = who + 1
        # The member counts as gone once it has clearly walked off (1.5 s after the turn).
        event_t = t_leave + 1.5
    n_done = k
    if kind == "join":
        # A newcomer approaches from behind-beside and takes a slot at the group's edge.
        side = rng.choice([-1, 1])
        t_join = rng.uniform(4.0, 6.5)
        edge = float(np.max(side * form[:, 1])) * side
        slot = np.array([rng.uniform(-0.3, 0.3), edge + side * rng.uniform(0.7, 0.9)])
        start_local = np.array([rng.uniform(-5.0, -2.5), side * rng.uniform(3.0, 5.0)])
        p = np.zeros((nt, 2))
        rots = np.stack([_rot(y) for y in yaw_t])
        j0 = int(t_join / DT)
        for i in range(nt):
            a = min(1.0, times[i] / t_join)
            s = a * a * (3 - 2 * a)  # smooth approach in the group frame
            local = (1 - s) * start_local + s * slot
            p[i] = centre[i] + rots[i] @ local
        people_pos.append(p)
        present.append(np.ones(nt, dtype=bool))
        event_id = k + 1
        event_t = times[min(j0, nt - 1)] + 1.0
        n_done += 1
    # Passers-by: oncoming beside the path, or crossing ahead; never through the group.
    half_w = float(np.abs(form[:, 1]).max())
    n_pass = n_total - n_done
    for _ in range(n_pass):
        t_meet = rng.uniform(3.0, duration_s)
        im = int(t_meet / DT)
        c_meet, y_meet = centre[im], yaw_t[im]
        if rng.random() < 0.5:
            lat = rng.choice([-1, 1]) * (half_w + rng.uniform(1.5, 3.5))
            meet = c_meet + _rot(y_meet) @ np.array([0.0, lat])
            heading = y_meet + math.pi + rng.normal(0, 0.1)
        else:
            ahead = rng.uniform(3.5, 6.0)
            meet = c_meet + _rot(y_meet) @ np.array([ahead, 0.0])
            heading = y_meet + rng.choice([-1, 1]) * math.pi / 2 + rng.normal(0, 0.2)
        v = rng.uniform(0.9, 1.4) * np.array([math.cos(heading), math.sin(heading)])
        p = meet + (times - t_meet)[:, None] * v
        people_pos.append(p)
        vis = np.abs(times - t_meet) <= rng.uniform(5.0, 9.0)
        present.append(vis)
    # Obstacles beside the path, each on a random side but never on both sides at once, close
    # enough that the cells beside the group on that side become unsafe while it passes.
    obstacles: list[np.ndarray] = []
    n_obs = int(rng.integers(1, 5))
    half = float(np.abs(form[:, 1]).max())
    along = np.sort(rng.uniform(3.0, duration_s, n_obs))
    for t_o in along:
        io = int(t_o / DT)
        side = rng.choice([-1, 1])
        lat = side * (half + rng.uniform(1.3, 2.4))
        c = centre[io] + _rot(yaw_t[io]) @ np.array([0.0, lat])
        if rng.random() < 0.6:
            obstacles.append(_box_points(c, (rng.uniform(1.0, 3.0), rng.uniform(0.4, 1.0)), yaw_t[io]))
        else:
            obstacles.append(_circle_points(c, rng.uniform(0.2, 0.4)))
    obs = np.concatenate(obstacles) if obstacles else np.zeros((0, 2))
    pos = np.stack(people_pos)
    vel = np.gradient(pos, DT, axis=1)
    # The robot starts beside the group, on a random side.
    r_side = rng.choice([-1, 1])
    r_local = np.array([-0.3, r_side * (half + 1.2)])
    r0 = centre[0] + _rot(yaw0) @ r_local
    queries = tuple(float(t) for t in np.arange(3.0, duration_s + 1e-9, 0.5))
    return GeneratedScene(
        index=index,
        kind=kind,
        ids=tuple(range(1, len(people_pos) + 1)),
        times=times,
        pos=pos,
        vel=vel,
        present=np.stack(present),
        obstacles=obs,
        base_members=members,
        event_id=event_id,
        event_t=event_t,
        robot_start=(float(r0[0]), float(r0[1]), float(yaw0)),
        query_times=queries,
    )


def observe(
    gs: GeneratedScene, t: float, robot: RobotState, rng: np.random.Generator, history_s: float = 4.0
) -> Scene:
    """The reasoner's view at time t: noisy tracks with history, obstacle points, the robot."""
    i = int(round(t / DT))
    tracks = []
    lo = max(0, i - int(history_s / DT))
    for p, pid in enumerate(gs.ids):
        if not gs.present[p, i]:
            continue
        seen = np.flatnonzero(gs.present[p, lo : i + 1]) + lo
        hist_xy = gs.pos[p, seen] + rng.normal(0.0, 0.03, (len(seen), 2))
        hist = np.column_stack([gs.times[seen], hist_xy])
        v = gs.vel[p, i] + rng.normal(0.0, 0.05, 2)
        tracks.append(
            Track(id=pid, t=t, x=float(hist_xy[-1, 0]), y=float(hist_xy[-1, 1]),
                  vx=float(v[0]), vy=float(v[1]), history=hist)
        )
    return Scene(t=t, robot=robot, tracks=tuple(tracks), obstacles=gs.obstacles)


# --------------------------------------------------------------------------------------
# the checker
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Criteria:
    """Thresholds of the three success criteria (see the module docstring)."""

    accompany_max_m: float = 2.5
    person_min_m: float = 0.8
    predict_s: float = 1.0
    obstacle_min_m: float = 0.5
    between_angle_deg: float = 120.0
    between_pair_max_m: float = 3.5
    front_max_m: float = 0.5
    corridor_margin_m: float = 0.5
    walking_mps: float = 0.3
    max_jump_m: float = 1.5
    change_grace_s: float = 3.0


@dataclass
class Verdict:
    """The checker's judgement of one answer."""

    valid: bool
    no_interference: bool
    smooth_social: bool
    reasons: list[str] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return self.valid and self.no_interference and self.smooth_social


def _group_frame(gs: GeneratedScene, i: int, members: frozenset[int]) -> tuple[np.ndarray, float, float]:
    """The group's centre, heading and speed at sample ``i``."""
    rows = [p for p, pid in enumerate(gs.ids) if pid in members and gs.present[p, i]]
    c = gs.pos[rows, i].mean(axis=0)
    v = gs.vel[rows, i].mean(axis=0)
    speed = float(np.linalg.norm(v))
    return c, (math.atan2(v[1], v[0]) if speed > 1e-6 else 0.0), speed


def _to_frame(p: np.ndarray, c: np.ndarray, yaw: float) -> np.ndarray:
    return _rot(-yaw) @ (np.asarray(p) - c)


def interference(gs: GeneratedScene, i: int, xy: np.ndarray, cr: Criteria) -> str | None:
    """Why the point ``xy`` interferes with a person or an obstacle at step i, or None."""
    here = gs.present[:, i]
    now = gs.pos[here, i]
    later = now + gs.vel[here, i] * cr.predict_s
    d_now = float(np.linalg.norm(now - xy, axis=1).min()) if len(now) else math.inf
    d_later = float(np.linalg.norm(later - xy, axis=1).min()) if len(later) else math.inf
    if d_now < cr.person_min_m:
        return f"{d_now:.2f} m from a person"
    if d_later < cr.person_min_m:
        return f"{d_later:.2f} m from where a person will be in {cr.predict_s:g} s"
    if len(gs.obstacles):
        d_o = float(np.linalg.norm(gs.obstacles - xy, axis=1).min())
        if d_o < cr.obstacle_min_m:
            return f"{d_o:.2f} m from an obstacle"
    return None


@dataclass
class _Memory:
    """What the smoothness rule needs from the previous answer of the same scene."""

    rel: np.ndarray | None = None  # group-relative offset of the previous answer


def check(
    gs: GeneratedScene,
    t: float,
    space: InteractionSpace,
    answer: CellAnswer,
    memory: _Memory,
    cr: Criteria,
) -> Verdict:
    """Judge one answer against the three criteria; updates ``memory`` for the next one."""
    i = int(round(t / DT))
    members = gs.members_at(t)
    reasons: list[str] = []
    cell = answer.cell
    if cell is None or not answer.ok:
        # The robot keeps walking to its last cell, so the next answer is judged against it.
        return Verdict(False, False, False, [f"no cell: {answer.error or 'empty answer'}"])
    xy = np.array([cell.x, cell.y])
    rows = [p for p, pid in enumerate(gs.ids) if pid in members and gs.present[p, i]]
    mpos = gs.pos[rows, i]
    # 1. valid region
    valid = True
    if not space.contains(cell.row, cell.col):
        valid = False
        reasons.append(f"cell ({cell.row}, {cell.col}) outside the {space.n_rows}x{space.n_cols} grid")
    else:
        centre = space.centres[cell.row - 1, cell.col - 1]
        if float(np.linalg.norm(centre - xy)) > 1e-6:
            valid = False
            reasons.append("cell centre does not match the grid")
        if space.unsafe[cell.row - 1, cell.col - 1]:
            valid = False
            reasons.append("cell flagged unsafe")
    d_member = float(np.linalg.norm(mpos - xy, axis=1).min())
    if d_member > cr.accompany_max_m:
        valid = False
        reasons.append(f"{d_member:.2f} m from the nearest member")
    # 2. no interference
    why = interference(gs, i, xy, cr)
    no_interference = why is None
    if why:
        reasons.append(why)
    # 3. smooth and socially appropriate
    social = True
    cos_max = math.cos(math.radians(cr.between_angle_deg))
    for a in range(len(mpos)):
        for b in range(a + 1, len(mpos)):
            if np.linalg.norm(mpos[a] - mpos[b]) > cr.between_pair_max_m:
                continue
            da, db = mpos[a] - xy, mpos[b] - xy
            if float(da @ db) / max(float(np.linalg.norm(da) * np.linalg.norm(db)), 1e-9) <= cos_max:
                social = False
                reasons.append("between two members")
                break
        if not social:
            break
    c, yaw, speed = _group_frame(gs, i, members)
    local_m = np.array([_to_frame(p, c, yaw) for p in mpos])
    rel = _to_frame(xy, c, yaw)
    if speed >= cr.walking_mps:
        in_corridor = local_m[:, 1].min() - cr.corridor_margin_m <= rel[1] <= local_m[:, 1].max() + cr.corridor_margin_m
        if in_corridor and rel[0] > local_m[:, 0].max() + cr.front_max_m:
            social = False
            reasons.append("in front of the walking group's path")
    changed = False
    if gs.event_t is not None:
        changed = 0.0 <= t - gs.event_t <= cr.change_grace_s
    if memory.rel is not None and not changed:
        jump = float(np.linalg.norm(rel - memory.rel))
        if jump > cr.max_jump_m:
            carried = c + _rot(yaw) @ memory.rel
            idx = space.index_of(carried)
            forced = idx is None or not space.is_safe(*idx) or interference(gs, i, carried, cr) is not None
            if not forced:
                social = False
                reasons.append(f"jumped {jump:.2f} m relative to the group without need")
    memory.rel = rel
    return Verdict(valid, no_interference, social, reasons)


# --------------------------------------------------------------------------------------
# the benchmark loop
# --------------------------------------------------------------------------------------
@dataclass
class AnswerRecord:
    """One scored answer, for the report and the CSV."""

    scene: int
    kind: str
    people: int
    t: float
    row: int | None
    col: int | None
    latency_s: float
    verdict: Verdict


SelectFn = Callable[[Scene, Group, InteractionSpace, Cell | None], CellAnswer]


def run_scene(
    gs: GeneratedScene,
    select: SelectFn,
    criteria: Criteria | None = None,
    space_params: SpaceParams | None = None,
    seed: int = 0,
    robot_speed_mps: float = 1.6,
    query_period_s: float = 0.5,
) -> list[AnswerRecord]:
    """Ask for a cell every ``query_period_s`` (from t = 3 s) and judge each answer.

    A slower period suits a network VLM (fewer calls); the robot keeps moving towards the
    last answer in between, as it would while waiting. Latency is the wall time of the
    ``select`` call (perf_counter), the same clock for every backend.
    """
    if query_period_s < DT:
        raise ValueError(f"query period must be at least {DT} s")
    step = max(1, int(round(query_period_s / 0.5)))
    query_times = gs.query_times[::step] if abs(query_period_s / 0.5 - step) < 1e-9 else tuple(
        float(t) for t in np.arange(gs.query_times[0], gs.times[-1] + 1e-9, query_period_s)
    )
    cr = criteria or Criteria()
    rng = np.random.default_rng([seed, gs.index, 7])
    robot_xy = np.array(gs.robot_start[:2])
    # Before the first answer the robot walks beside the group: it is carried along with it.
    i0 = 0
    rvel = np.zeros(2)
    memory = _Memory()
    previous: Cell | None = None
    target_rel: np.ndarray | None = None
    records = []
    for t in query_times:
        i = int(round(t / DT))
        members = gs.members_at(t)
        # Move the robot up to t: towards the last chosen cell, carried along with the group.
        for j in range(i0 + 1, i + 1):
            c, yaw, _ = _group_frame(gs, j, members)
            c0, _, _ = _group_frame(gs, j - 1, members)
            before = robot_xy
            if target_rel is None:
                robot_xy = robot_xy + (c - c0)
            else:
                step = c + _rot(yaw) @ target_rel - robot_xy
                dist = float(np.linalg.norm(step))
                max_step = robot_speed_mps * DT
                robot_xy = robot_xy + (step if dist <= max_step else step / dist * max_step)
            rvel = (robot_xy - before) / DT
        i0 = i
        c, yaw, _ = _group_frame(gs, i, members)
        # Body-frame velocity with the robot facing the group's heading.
        body = _rot(-yaw) @ rvel
        robot = RobotState(t=t, x=float(robot_xy[0]), y=float(robot_xy[1]), yaw=yaw,
                           vx=float(body[0]), vy=float(body[1]))
        scene = observe(gs, t, robot, rng)
        group = Group(frozenset(m for m in members if scene.track(m) is not None), t)
        space = build_space(scene, group, space_params)
        t0 = time.perf_counter()
        answer = select(scene, group, space, previous)
        latency = time.perf_counter() - t0
        verdict = check(gs, t, space, answer, memory, cr)
        if answer.ok and answer.cell is not None:
            previous = answer.cell
            target_rel = _to_frame(answer.cell.position, c, yaw)
        records.append(
            AnswerRecord(
                gs.index, gs.kind, gs.n_people, t,
                answer.cell.row if answer.cell else None, answer.cell.col if answer.cell else None,
                latency, verdict,
            )
        )
    return records


@dataclass(frozen=True)
class CellsReport:
    """Aggregates over all answers: success and per-criterion rates (%), latency (ms)."""

    backend: str
    scenes: int
    answers: int
    success_pct: float
    valid_pct: float
    no_interference_pct: float
    smooth_social_pct: float
    scene_success_pct: float
    latency_ms_median: float
    latency_ms_p95: float
    latency_ms_median_12: float | None
    by_kind: dict[str, float]
    failures: list[str]

    def as_dict(self) -> dict:
        return {
            "backend": self.backend,
            "scenes": self.scenes,
            "answers": self.answers,
            "success_pct": self.success_pct,
            "criteria_pct": {
                "valid_region": self.valid_pct,
                "no_interference": self.no_interference_pct,
                "smooth_social": self.smooth_social_pct,
            },
            "scene_success_pct": self.scene_success_pct,
            "latency_ms": {
                "median": self.latency_ms_median,
                "p95": self.latency_ms_p95,
                "median_12_people": self.latency_ms_median_12,
            },
            "success_pct_by_kind": self.by_kind,
            "failures": self.failures,
        }


def summarise(backend: str, records: list[AnswerRecord], max_failures: int = 20) -> CellsReport:
    """Rates over answers; a scene succeeds if every one of its answers does."""
    if not records:
        raise ValueError("no answers to summarise")

    def pct(xs: list[bool]) -> float:
        return 100.0 * sum(xs) / len(xs)

    lat = np.array([r.latency_s for r in records]) * 1e3
    lat12 = np.array([r.latency_s for r in records if r.people == 12]) * 1e3
    scenes: dict[int, list[AnswerRecord]] = {}
    for r in records:
        scenes.setdefault(r.scene, []).append(r)
    kinds = sorted({r.kind for r in records})
    fails = [
        f"scene {r.scene} ({r.kind}, {r.people} people) t={r.t:.1f}: cell ({r.row}, {r.col}): "
        + "; ".join(r.verdict.reasons)
        for r in records
        if not r.verdict.success
    ]
    return CellsReport(
        backend=backend,
        scenes=len(scenes),
        answers=len(records),
        success_pct=pct([r.verdict.success for r in records]),
        valid_pct=pct([r.verdict.valid for r in records]),
        no_interference_pct=pct([r.verdict.no_interference for r in records]),
        smooth_social_pct=pct([r.verdict.smooth_social for r in records]),
        scene_success_pct=pct([all(x.verdict.success for x in rs) for rs in scenes.values()]),
        latency_ms_median=float(np.median(lat)),
        latency_ms_p95=float(np.percentile(lat, 95)),
        latency_ms_median_12=float(np.median(lat12)) if len(lat12) else None,
        by_kind={k: pct([r.verdict.success for r in records if r.kind == k]) for k in kinds},
        failures=fails[:max_failures],
    )
