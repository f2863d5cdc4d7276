"""The two questions the companion asks its reasoner: who is the group, and which cell to walk in.

Each is a :class:`~bt_companion.reasoning.asking.Question`: the shared steps (poll, trigger,
choose, ask, record) live there; here is only what differs per question. The skills
IdentifyGroup and SelectCell are thin adapters that read ports, call ``step`` and write ports.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from bt_companion.model import STANDING_SPEED_MPS, Cell, Group, Scene
from bt_companion.reasoning.asking import AskConfig, Choice, Question, Rejected, ServiceLike
from bt_companion.reasoning.base import CellAnswer, GroupAnswer
from bt_companion.reasoning.evidence import EvidenceConfig, Settled, settle_group_answer
from bt_companion.reasoning.parse import AnswerRejected, check_cell
from bt_companion.reasoning.worker import Delivered
from bt_companion.settings import check_settings, setting
from bt_companion.space import InteractionSpace, build_space

log = logging.getLogger(__name__)


# -- who is the group --------------------------------------------------------------------------
@dataclass(frozen=True)
class GroupQuestionConfig(AskConfig):
    """The group question's own knobs, besides the shared ones."""

    near_m: float = setting(3.0, "a track appearing or vanishing this close to a member asks again", minimum=0.0)
    hold_s: float = setting(1.5, "hold the last group this long when no reasoner can name one", minimum=0.0)
    check_evidence: bool = setting(True, "hold a reasoner's group answer against the tracks before it steers")

    def __post_init__(self) -> None:
        check_settings(self)


@dataclass(frozen=True)
class GroupTick:
    """The group question's inputs on one tick."""

    scene: Scene

    @property
    def live(self) -> frozenset[int]:
        return self.scene.track_ids


class GroupQuestion(Question[GroupTick, Group]):
    """Who is the companion group: the reasoner's answer while fresh, else the geometric reasoner's.

    Asked on a period, at once when a track appears or vanishes near the group, and on
    ``requery``. An answer is used while fresh and only with its members that are live
    tracks; if neither the reasoner nor the fallback can name a group, the last group (its
    live members) is held for ``hold_s``; after that the value is None: the group is lost.
    Another reasoner's answer (not the geometric fallback's own) is first held against the
    tracks (``reasoning/evidence.py``): a named stranger is left out, a dropped member who
    still walks in step is kept, and each disagreement is counted and logged.
    """

    name = "group"
    config: GroupQuestionConfig
    default_max_age_s = 30.0  # who is in the group changes slowly; the evidence says when it did

    def __init__(self, config: GroupQuestionConfig, evidence: EvidenceConfig | None = None) -> None:
        super().__init__(config)
        self.evidence = evidence or EvidenceConfig()
        self.disagreements = 0  # answers the tracks contradicted (see reasoning/evidence.py)
        self.last_disagreement = ""
        self.contradictions = 0  # answers outlived by a membership change (see membership_changed_since)
        self._judge = False
        self._service: ServiceLike | None = None
        self._named_t: float | None = None
        self._last_ids: frozenset[int] = frozenset()
        self._asked_evidence: dict[float, frozenset[int]] = {}  # scene time asked about -> members the tracks said
        self._contradicted: float | None = None  # the scene time of the answer last found contradicted

    def step(self, service: ServiceLike, tick: GroupTick, requery: int, now: float) -> Choice[Group]:
        # The fallback's own answers are the evidence; only another reasoner's are held against it.
        self._judge = self.config.check_evidence and service.fallback_is_distinct
        self._service = service
        return super().step(service, tick, requery, now)

    def on_asked(self, tick: GroupTick) -> None:
        """Remember who the tracks said was in the group when the question was asked."""
        if not self._judge:
            return
        self._asked_evidence[tick.scene.t] = self._evidence_members(tick)
        while len(self._asked_evidence) > 16:  # answers come back in order; older questions are done with
            del self._asked_evidence[min(self._asked_evidence)]

    def _evidence_members(self, tick: GroupTick) -> frozenset[int]:
        """The members the geometric reasoner sees in the tracks now (its cached answer, as the fallback's)."""
        service = self._service
        if service is None:
            return frozenset()
        answer = self.fallback_cache.get(self.fallback_key(tick), self.now,
                                         lambda: self.ask_fallback(service.fallback, tick),
                                         lambda cached: self.fallback_still_valid(cached, tick))
        value = self.accept_fallback(answer, tick)
        return frozenset() if isinstance(value, Rejected) else value.members

    def membership_changed_since(self, answer_t: float, members: frozenset[int], tick: GroupTick) -> str:
        """What the tracks say changed since the scene an answer is about, that the answer does not have.

        Why: a VLM answer takes seconds to come and stays in force far longer (``max_age_s``),
        so it is applied to the tracks it names until the evidence says the membership changed
        after it was asked: a named member the tracks no longer count in the group (left), or a
        track they count now but did not then and the answer lacks (joined, or a member's track
        seen again under a new ID). What the answer decided about the scene it saw stands: the
        evidence then and now are both the geometric reasoner's, so its view of that scene is
        not held against the answer, only its change since. Empty when nothing contradicts it.
        """
        then = self._asked_evidence.get(answer_t)
        if not then:
            return ""
        now = self._evidence_members(tick)
        if not now:  # the geometric reasoner names nobody now: no evidence either way
            return ""
        left = (then - now) & members
        joined = (now - then) - members
        parts = []
        if left:
            parts.append(f"{sorted(left)} left")
        if joined:
            parts.append(f"{sorted(joined)} joined")
        return " and ".join(parts)

    def changed(self, tick: GroupTick) -> bool:
        """A track appeared or vanished within ``near_m`` of a member (or of the robot, at first)."""
        live = tick.live
        if not self._last_ids or live == self._last_ids:
            return False
        group = self.previous
        anchors = [tr.position for tr in tick.scene.tracks if group is not None and tr.id in group]
        anchors.append(tick.scene.robot.position)
        anchor = np.array(anchors)
        for tr in tick.scene.tracks:
            if tr.id not in self._last_ids and \
                    np.min(np.linalg.norm(anchor - tr.position, axis=1)) <= self.config.near_m:
                return True
        vanished = self._last_ids - live
        return bool(group is not None and vanished & group.members)

    def request(self, tick: GroupTick, in_force: Group | None) -> tuple[Any, ...]:
        return (tick.scene, in_force)

    def accept(self, fresh: Delivered[Any], tick: GroupTick) -> Group | Rejected:
        members = frozenset(fresh.answer.group.members & tick.live)
        if not members:
            return Rejected("its members are gone")
        if self._judge:
            settled = settle_group_answer(tick.scene, members, self.previous, self.evidence)
            if settled.disagrees:
                self._note_disagreement(fresh, settled)
            if not settled.members:
                return Rejected(f"the tracks contradict it: {settled.describe()}")
            members = settled.members
            changed = self.membership_changed_since(fresh.answer.t, members, tick)
            if changed:
                if self._contradicted != fresh.answer.t:  # once per answer: count, log, ask again at once
                    self._contradicted = fresh.answer.t
                    self.contradictions += 1
                    self.schedule.trigger()
                    self.decisions.record(self.now, "reject", question=self.name, partial=True,
                                          reason=f"membership changed since the answer: {changed}")
                return Rejected(f"membership changed since: {changed}")
        return Group(members=members, t=fresh.answer.t)

    def _note_disagreement(self, fresh: Delivered[Any], settled: Settled) -> None:
        """Count each contradicted answer once (it is re-judged every tick while fresh) and log it."""
        key = f"{fresh.submitted_t}:{settled.describe()}"
        if key != self.last_disagreement:
            self.disagreements += 1
            self.last_disagreement = key
            log.info("group answer about t=%.2f disagrees with the tracks: %s", fresh.answer.t, settled.describe())
            self.decisions.record(self.now, "reject", question=self.name, partial=True,
                                  reason=f"the tracks disagree: {settled.describe()}",
                                  answered=fresh.answer.group.members, used=settled.members)

    def describe_answer(self, answer: Any) -> dict[str, Any]:
        return {"members": answer.group.members if answer.group is not None else None}

    def fallback_key(self, tick: GroupTick) -> Any:
        return (tick.live, self._last_requery)

    def ask_fallback(self, fallback: Any, tick: GroupTick) -> GroupAnswer:
        answer: GroupAnswer = fallback.identify_group(tick.scene, self.previous)
        return answer

    def accept_fallback(self, answer: GroupAnswer, tick: GroupTick) -> Group | Rejected:
        members = answer.group.members & tick.live if answer.ok and answer.group is not None else frozenset()
        if not members:
            return Rejected(answer.error or "no members")
        return Group(members=frozenset(members), t=tick.scene.t)

    def when_none(self, tick: GroupTick, now: float, why: str) -> Choice[Group]:
        held = self.previous
        if held is not None and self._named_t is not None and now - self._named_t <= self.config.hold_s:
            members = held.members & tick.live
            if members:
                return Choice(Group(members=frozenset(members), t=held.t), "held (no reasoner names a group)", True)
        return Choice(None, f"group lost ({why})", True)

    def on_named(self, now: float) -> None:
        self._named_t = now

    def on_tick_done(self, tick: GroupTick, choice: Choice[Group]) -> None:
        self._last_ids = tick.live


# -- which cell ------------------------------------------------------------------------------
@dataclass(frozen=True)
class CellTick:
    """The cell question's inputs on one tick."""

    scene: Scene
    group: Group
    space: InteractionSpace


class CellQuestion(Question[CellTick, Cell]):
    """Which cell to walk in: the reasoner's answer while fresh -> the geometric reasoner -> none.

    Asked on a period and whenever the group changes (or on ``requery``). An answer is used
    while fresh, if it was asked about the same group, and if its cell is in the grid and
    safe *now*: the grid moves with the group, so the centre is taken from the live grid,
    and if the grid changed shape since, the cell at the same place relative to the group is
    used (:func:`live_slot`: the same distance behind the last member or beside the outermost
    one, the same share of the group's extent level with it). With no safe cell the value is
    None, so that a FixedCell sibling
    (in a Selector) takes over.

    Another reasoner's answer (a VLM's, seconds old when it comes) is kept longer
    (``default_max_age_s``) and held to its place beside the group: when a member left or
    joined since it was asked (the groups share at least half the current members), it is
    carried over by its place in the group's frame until the answer for the new group comes;
    when its cell is now unsafe by a wobble of the tracks, a safe neighbour is used
    (:func:`nudge_to_safe`). The geometric reasoner's own answers are simply asked again.
    """

    name = "cell"

    def __init__(self, config: AskConfig) -> None:
        super().__init__(config)
        self._asked_members: frozenset[int] | None = None

    def changed(self, tick: CellTick) -> bool:
        """The group changed since the last question. A grid that only changed shape is no
        reason to ask: the answer is carried over by position."""
        return self._asked_members is not None and self._asked_members != tick.group.members

    def request(self, tick: CellTick, in_force: Cell | None) -> tuple[Any, ...]:
        return (tick.scene, tick.group, tick.space, in_force)

    def forecast(self, tick: CellTick, ahead_s: float) -> CellTick:
        """The scene ``ahead_s`` on, and the grid built there: an answer seconds late is about a
        place the group has walked away from (in a passage, a cell beside the group asked at its
        entrance is in a wall when the answer comes). The members move on together at the group's
        mean velocity, everyone else and the robot at their own; the obstacles stay; the grid
        keeps the live one's parameters and heading."""
        scene = tick.scene
        members = tick.group.members
        # the members keep their formation (they walk on at the group's mean velocity), so the grid
        # asked about has the live grid's shape and an answer maps back cell for cell; a member's own
        # sideways drift is no forecast of the group (a veer is a leave, for the group question)
        group_v = np.array([tr.velocity for tr in scene.tracks if tr.id in members], dtype=float).reshape(-1, 2)
        gvx, gvy = (group_v.mean(axis=0) if len(group_v) else np.zeros(2)).tolist()

        def moved(tr: Any) -> Any:
            vx, vy = (gvx, gvy) if tr.id in members else (tr.vx, tr.vy)
            x, y = tr.x + vx * ahead_s, tr.y + vy * ahead_s
            return dataclasses.replace(tr, t=tr.t + ahead_s, x=x, y=y,
                                       history=np.vstack([tr.history.reshape(-1, 3), [[tr.t + ahead_s, x, y]]]))

        tracks = tuple(moved(tr) for tr in scene.tracks)
        r = scene.robot
        c, s = math.cos(r.yaw), math.sin(r.yaw)  # the robot's velocity is in its body frame
        robot = dataclasses.replace(r, t=r.t + ahead_s, x=r.x + (c * r.vx - s * r.vy) * ahead_s,
                                    y=r.y + (s * r.vx + c * r.vy) * ahead_s)
        ahead = dataclasses.replace(scene, t=scene.t + ahead_s, robot=robot, tracks=tracks)
        heading = tick.space.yaw if tick.space.frame == "heading" else None
        try:
            space = build_space(ahead, tick.group, tick.space.params, heading=heading)
        except ValueError:  # no member visible: cannot happen for a tick that has a space, but be safe
            return tick
        return dataclasses.replace(tick, scene=ahead, space=space)

    def on_asked(self, tick: CellTick) -> None:
        self._asked_members = tick.group.members

    def accept(self, fresh: Delivered[Any], tick: CellTick) -> Cell | Rejected:
        _, asked_group, asked_space, _ = fresh.request
        same_group = asked_group.members == tick.group.members
        if not same_group and (not self.distinct
                               or 2 * len(asked_group.members & tick.group.members) < len(tick.group.members)):
            return Rejected("answer is about another group")
        # the group gained or lost a member since: the answer is carried over by its place in
        # the group's frame (beside the group, level with it), until the answer asked for the
        # new group comes; a group mostly of other people is another group
        slot = live_slot(fresh.answer.cell, asked_space, tick.space, by_place=not same_group)
        if slot is None:
            return Rejected("grid changed shape")
        try:
            return check_cell(slot[0], slot[1], tick.space)
        except AnswerRejected as exc:
            answered = fresh.answer.cell
            became_unsafe = asked_space.is_safe(answered.row, answered.col)  # it was safe when answered
            if exc.reason != "unsafe_cell" or not became_unsafe or not self.distinct:
                return Rejected(f"answer now {exc.reason}")  # (the geometric one re-chooses instead)
            nudged = nudge_to_safe(slot[0], slot[1], tick.space, tick.scene)
            if nudged is None:
                return Rejected(f"answer now {exc.reason}")
            return tick.space.cell(*nudged)

    def fallback_key(self, tick: CellTick) -> Any:
        return (tick.group.members, (tick.space.n_rows, tick.space.n_cols))

    def ask_fallback(self, fallback: Any, tick: CellTick) -> CellAnswer:
        answer: CellAnswer = fallback.select_cell(tick.scene, tick.group, tick.space, self.previous)
        return answer

    def fallback_still_valid(self, answer: CellAnswer, tick: CellTick) -> bool:
        """A cached cell that is no longer safe in the live grid is asked for again."""
        return answer.ok and answer.cell is not None and tick.space.is_safe(answer.cell.row, answer.cell.col)

    def accept_fallback(self, answer: CellAnswer, tick: CellTick) -> Cell | Rejected:
        if not answer.ok or answer.cell is None:  # ok means a cell; the test narrows the type
            return Rejected(f"{answer.error or 'no safe cell'} (fixed cell takes over)")
        try:
            return check_cell(answer.cell.row, answer.cell.col, tick.space)
        except AnswerRejected as exc:
            return Rejected(f"geometric cell {exc.reason}")

    def when_none(self, tick: CellTick, now: float, why: str) -> Choice[Cell]:
        return Choice(None, f"none: {why}", True)

    def describe_answer(self, answer: Any) -> dict[str, Any]:
        cell = answer.cell
        return {"cell": None if cell is None else [cell.row, cell.col]}


def nudge_to_safe(row: int, col: int, space: InteractionSpace, scene: Scene) -> tuple[int, int] | None:
    """A safe cell next to (row, col) (one of its eight neighbours), or None if none is safe.

    Why: the grid moves with the group and marks cells within the clearance of a person as
    unsafe, so a chosen cell at the edge of that zone flickers unsafe as the members' tracked
    positions wobble by centimetres. The answer named a place beside the group; a neighbour
    half a cell away is that place still, while dropping the answer would hand the robot to the
    fallback's (possibly other) cell and back every few ticks. The nearest neighbour wins
    (edges before corners), then the one farthest from any person. A cell that is unsafe
    with no safe neighbour is rejected as before.
    """
    people = np.array([tr.position for tr in scene.tracks], dtype=float).reshape(-1, 2)
    best: tuple[float, float, tuple[int, int]] | None = None
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            r, c = row + dr, col + dc
            if (dr, dc) == (0, 0) or not space.contains(r, c) or not space.is_safe(r, c):
                continue
            centre = space.centres[r - 1, c - 1]
            clearance = float(np.min(np.linalg.norm(people - centre, axis=1))) if len(people) else math.inf
            key = (float(abs(dr) + abs(dc)), -clearance, (r, c))
            if best is None or key[:2] < best[:2]:
                best = key
    return None if best is None else best[2]


def live_slot(answered: Cell, asked: InteractionSpace, live: InteractionSpace,
              by_place: bool = False) -> tuple[int, int] | None:
    """The answered cell in the live grid: the same (row, col), or, if the grid changed shape
    (or ``by_place``: the group changed), the live cell at the same place relative to the group.

    The grid's shape follows the group's extent, so it gains or loses a row when a member's
    tracked position jitters across a cell boundary, and a column or three when the group
    falls into single file or spreads out again. The (row, col) of a grid of another shape
    names another place; the cell's place in the group's frame is what the model chose, so
    that is carried over (:func:`place_in_group_frame`). None if that place is outside the
    live grid.
    """
    if not by_place and (asked.n_rows, asked.n_cols) == (live.n_rows, live.n_cols):
        return answered.row, answered.col
    local = place_in_group_frame(asked.to_local(np.array([answered.x, answered.y])), asked, live)
    return live.index_of(live.to_odom(local))


def place_in_group_frame(local: np.ndarray, asked: InteractionSpace, live: InteractionSpace) -> np.ndarray:
    """A point of ``asked``'s grid frame, moved to the same place relative to ``live``'s group.

    Per axis of the group's frame (along its walk, across it): a point beyond the members'
    extent (behind the last member, beside the outermost one) keeps its distance from that
    edge; a point within the extent keeps its share of it. Why not the offset from the centre:
    a group that falls into single file grows metres long and narrow, and one that spreads out
    again shrinks back; a cell 1.5 m behind the last member, measured from the centre, would
    then be inside the group or beyond the end of the grid, while "behind the group, at this
    distance" and "beside it, at this gap" are what a chosen cell means. It is also how eq. 3
    anchors the grid to the members' extent, so a cell behind (beside on the right of) the
    group keeps its column (row) number, counted from the grid's near end.
    """
    out = np.array(local, dtype=float)
    for axis, (lo, hi, lo2, hi2) in enumerate(((asked.x_min, asked.x_max, live.x_min, live.x_max),
                                               (asked.y_min, asked.y_max, live.y_min, live.y_max))):
        q = float(out[axis])
        if q < lo:
            out[axis] = lo2 + (q - lo)
        elif q > hi:
            out[axis] = hi2 + (q - hi)
        else:  # within the extent (a group in single file has none across: its lane is its middle)
            share = (q - lo) / (hi - lo) if hi > lo else 0.5
            out[axis] = lo2 + share * (hi2 - lo2)
    return out


def walk_yaw(scene: Scene, group: Group) -> float | None:
    """Face the way the group walks (mean member velocity), or None when it stands still."""
    vs = [tr.velocity for tr in scene.tracks if tr.id in group.members]
    if not vs:
        return None
    v = np.mean(vs, axis=0)
    return float(math.atan2(v[1], v[0])) if float(np.hypot(*v)) > STANDING_SPEED_MPS else None


__all__ = ["CellQuestion", "CellTick", "GroupQuestion", "GroupQuestionConfig", "GroupTick", "live_slot",
           "nudge_to_safe", "place_in_group_frame", "walk_yaw"]
