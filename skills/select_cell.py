"""SelectCell: choose the cell of the interaction space to walk in, with fallbacks."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import py_trees
from py_trees.ports import PortInformation

from bt_companion.model import Cell, Goal, Group, RobotState, Scene
from bt_companion.reasoning.parse import AnswerRejected, check_cell
from bt_companion.reasoning.service import ReasonerService
from bt_companion.space import InteractionSpace
from bt_companion.tree.context import Context
from bt_companion.tree.skill import Param, Skill

Status = py_trees.common.Status


class SelectCell(Skill):
    """Pick the companion cell: the reasoner's answer while fresh -> geometric reasoner -> FAILURE.

    The reasoner is asked without blocking, on a period and whenever the group changes
    (or ``requery`` is bumped). Its (row, col) is used while fresh, if it was asked about
    the same group, and if that cell is in the grid and safe *now*: the grid moves with
    the group, so the centre is taken from the live grid, and if the grid changed shape
    since, the cell at the same place relative to the group is used. Else the
    geometric reasoner answers on the tick. If it finds no safe cell either, the skill fails
    so that a FixedCell sibling (in a Selector) takes over. ``source`` on the blackboard
    says which is in force.
    """

    INPUT_PORTS = {
        "space": PortInformation(data_type=InteractionSpace, required=True,
                                 description="the group's interaction space"),
        "group": PortInformation(data_type=Group, required=True, description="the companion group"),
        "tracks": PortInformation(data_type=tuple, required=True, description="tracked people (model.Track)"),
        "robot": PortInformation(data_type=RobotState, required=True, description="robot state in odom"),
        "obstacles": PortInformation(data_type=np.ndarray, required=False,
                                     description="(K, 2) obstacle points in odom"),
        "requery": PortInformation(data_type=int, required=False, default_value=0,
                                   description="a change asks for a new cell at once"),
    }
    OUTPUT_PORTS = {
        "goal": PortInformation(data_type=Goal, required=True, description="where to walk (the cell's centre)"),
        "cell": PortInformation(data_type=Cell, required=False, description="the chosen cell"),
        "source": PortInformation(data_type=str, required=False, description="which answer is in force"),
        "stats": PortInformation(data_type=dict, required=False,
                                 description="reasoner stats (calls, latency_s, fallback_s, rejections)"),
    }
    PARAMETERS = {
        "reasoner": Param(str, default="vlm", description="reasoner profile from the run config's 'reasoners'"),
        "period_s": Param(float, default=None, nullable=True, minimum=0.0,
                          description="re-ask this often (default: the profile's period_s)"),
        "fallback_period_s": Param(float, default=0.5, minimum=0.0,
                                   description="recompute the geometric fallback this often while in force"),
    }

    def __init__(self, name: str | None = None, **params: Any) -> None:
        super().__init__(name=name, **params)
        self._service: ReasonerService | None = None
        self._previous: Cell | None = None
        self._last_ask: float | None = None
        self._last_requery = 0
        self._asked_members: frozenset[int] | None = None
        self._want = False
        self._fallback: tuple[float, tuple, Any] | None = None

    def on_setup(self, context: Context) -> None:
        self._service = ReasonerService.for_context(context, self.params.reasoner)

    def update(self) -> Status:
        service = self._service
        if service is None:
            raise RuntimeError(f"{self.name}: update() before setup(context=...)")
        space = self.read_input("space")
        group = self.read_input("group")
        tracks = self.read_input("tracks")
        robot = self.read_input("robot")
        if space is None or group is None or tracks is None or robot is None:
            self.feedback_message = "no space, group, tracks or robot yet"
            return Status.FAILURE
        obstacles = self.read_input("obstacles")
        obstacles = np.zeros((0, 2)) if obstacles is None else np.asarray(obstacles, dtype=float).reshape(-1, 2)
        scene = Scene(t=robot.t, robot=robot, tracks=tuple(tracks), obstacles=obstacles)
        now = self.clock.now()
        channel = service.channels["cell"]
        channel.poll()
        cell, source, fallback = self._choose(scene, group, space, service, now)
        if self._should_ask(now, group, service):
            # The cell in force now is the previous answer the reasoner keeps to (stability).
            channel.submit(scene, group, space, cell if cell is not None else self._previous)
            self._last_ask = now
            self._asked_members = group.members
            self._want = False
            if channel.poll() is not None:  # an inline reasoner without a latency model answers at once
                cell, source, fallback = self._choose(scene, group, space, service, now)
        service.note_source("cell", source, fallback)
        self._set_output("stats", service.stats())
        self._set_output("source", source)
        if cell is None:
            self.feedback_message = source
            return Status.FAILURE
        self._previous = cell
        self._set_output("cell", cell)
        self._set_output("goal", Goal(x=cell.x, y=cell.y, yaw=_walk_yaw(scene, group), t=now, source=source))
        self.feedback_message = f"cell (row {cell.row}, col {cell.col}) from {source}"
        return Status.SUCCESS

    def _should_ask(self, now: float, group: Group, service: ReasonerService) -> bool:
        """Ask when the channel is free and the period is up or the group changed.

        A trigger during a request in flight is remembered and asked when the channel is
        free, with the newest space and the cell in force then (see IdentifyGroup). A grid
        that only changed shape is no reason to ask: the answer is carried over by position
        (see ``_live_slot``).
        """
        requery = int(self.read_input("requery", 0) or 0)
        regrouped = self._asked_members is not None and self._asked_members != group.members
        if requery != self._last_requery or regrouped:
            self._want = True
        self._last_requery = requery
        if service.channels["cell"].busy:
            return False
        period = self.params.period_s if self.params.period_s is not None else service.profile.period_s
        due = self._last_ask is None or now - self._last_ask >= period - 1e-9
        return due or self._want

    def _choose(self, scene: Scene, group: Group, space: InteractionSpace, service: ReasonerService,
                now: float) -> tuple[Cell | None, str, bool]:
        """(cell, source, fallback in force) for this tick."""
        channel = service.channels["cell"]
        fresh = channel.fresh(now)
        why = "no answer yet"
        if fresh is not None:
            _, asked_group, asked_space, _ = fresh.request
            slot = _live_slot(fresh.answer.cell, asked_space, space)
            if asked_group.members != group.members:
                why = "answer is about another group"
            elif slot is None:
                why = "grid changed shape"
            else:
                try:
                    cell = check_cell(slot[0], slot[1], space)
                except AnswerRejected as exc:
                    why = f"answer now {exc.reason}"
                else:
                    return cell, service.label, False
        elif channel.last_error:
            why = channel.last_error.split(":")[0]
        elif channel.latest is not None:
            why = "answer stale"
        answer = self._fallback_answer(scene, group, space, service, now)
        if answer.ok:
            try:
                cell = check_cell(answer.cell.row, answer.cell.col, space)
            except AnswerRejected as exc:
                return None, f"none: geometric cell {exc.reason}", True
            if not service.fallback_is_distinct:
                return cell, service.label, False
            return cell, f"geometric (fallback: {why})", True
        return None, f"none: {answer.error or 'no safe cell'} (fixed cell takes over)", True

    def _fallback_answer(self, scene: Scene, group: Group, space: InteractionSpace, service: ReasonerService,
                         now: float):
        """The geometric cell, recomputed every ``fallback_period_s``, on a new group or grid
        shape, or when the cached cell is no longer safe in the live grid."""
        key = (group.members, (space.n_rows, space.n_cols))
        cached = self._fallback
        if cached is not None and cached[1] == key and now - cached[0] < self.params.fallback_period_s - 1e-9:
            answer = cached[2]
            if answer.ok and space.is_safe(answer.cell.row, answer.cell.col):
                return answer
        answer = service.fallback.select_cell(scene, group, space, self._previous)
        self._fallback = (now, key, answer)
        return answer

    def on_shutdown(self) -> None:
        if self._service is not None:
            self._service.close()
            self._service = None


def _live_slot(answered: Cell, asked: InteractionSpace, live: InteractionSpace) -> tuple[int, int] | None:
    """The answered cell in the live grid: the same (row, col), or, if the grid changed shape,
    the live cell at the same place relative to the group.

    The grid's shape follows the group's extent, so it gains or loses a row when a member's
    tracked position jitters across a cell boundary. The (row, col) of a grid of another
    shape names another place; the cell's position in the group's frame (relative to the
    group centre, along its heading) is what the model chose, so that is carried over.
    None if that place is outside the live grid.
    """
    if (asked.n_rows, asked.n_cols) == (live.n_rows, live.n_cols):
        return answered.row, answered.col
    local = asked.to_local(np.array([answered.x, answered.y]))
    return live.index_of(live.to_odom(local))


def _walk_yaw(scene: Scene, group: Group) -> float | None:
    """Face the way the group walks (mean member velocity), or None when it stands still."""
    vs = [tr.velocity for tr in scene.tracks if tr.id in group.members]
    if not vs:
        return None
    v = np.mean(vs, axis=0)
    return float(math.atan2(v[1], v[0])) if float(np.hypot(*v)) > 0.2 else None


__all__ = ["SelectCell"]
