"""IdentifyGroup: keep the companion group current, from the reasoner or its geometric fallback."""

from __future__ import annotations

from typing import Any

import numpy as np
import py_trees
from py_trees.ports import PortInformation

from bt_companion.model import Group, RobotState, Scene
from bt_companion.reasoning.service import ReasonerService
from bt_companion.tree.context import Context
from bt_companion.tree.skill import Param, Skill

Status = py_trees.common.Status


class IdentifyGroup(Skill):
    """Who is the companion group: the reasoner's answer while fresh, else the geometric reasoner's.

    The reasoner (a profile from the run config, ``vlm`` by default) is asked without
    blocking: on a period, at once when a track appears or vanishes near the group, and
    when ``requery`` changes (CheckMembershipChange bumps it). Its answer is used while it
    is fresh and its members are live tracks; otherwise the geometric reasoner answers on
    the tick. If neither can name a group, the last group (its live members) is held for
    ``hold_s``; after that the skill fails: the group is lost. ``source`` says which answer
    is in force (``vlm:openai``, ``geometric (fallback: ...)``, ``held``).
    """

    INPUT_PORTS = {
        "tracks": PortInformation(data_type=tuple, required=True, description="tracked people (model.Track)"),
        "robot": PortInformation(data_type=RobotState, required=True, description="robot state in odom"),
        "obstacles": PortInformation(data_type=np.ndarray, required=False,
                                     description="(K, 2) obstacle points in odom"),
        "requery": PortInformation(data_type=int, required=False, default_value=0,
                                   description="a change asks the reasoner again at once"),
    }
    OUTPUT_PORTS = {
        "group": PortInformation(data_type=Group, required=True, description="the believed companion group"),
        "scene": PortInformation(data_type=Scene, required=False, description="the scene the group is about"),
        "source": PortInformation(data_type=str, required=False, description="which answer is in force"),
        "stats": PortInformation(data_type=dict, required=False,
                                 description="reasoner stats (calls, latency_s, fallback_s, rejections)"),
    }
    PARAMETERS = {
        "reasoner": Param(str, default="vlm", description="reasoner profile from the run config's 'reasoners'"),
        "period_s": Param(float, default=None, nullable=True, minimum=0.0,
                          description="re-ask this often (default: the profile's period_s)"),
        "near_m": Param(float, default=3.0, minimum=0.0,
                        description="a track appearing or vanishing this close to a member asks again"),
        "hold_s": Param(float, default=1.5, minimum=0.0,
                        description="hold the last group this long when no reasoner can name one"),
        "fallback_period_s": Param(float, default=0.5, minimum=0.0,
                                   description="recompute the geometric fallback this often while in force"),
    }

    def __init__(self, name: str | None = None, **params: Any) -> None:
        super().__init__(name=name, **params)
        self._service: ReasonerService | None = None
        self._group: Group | None = None
        self._named_t: float | None = None
        self._last_ask: float | None = None
        self._last_requery: int = 0
        self._want = False
        self._fallback: tuple[float, tuple, Any] | None = None
        self._last_ids: frozenset[int] = frozenset()

    def on_setup(self, context: Context) -> None:
        self._service = ReasonerService.for_context(context, self.params.reasoner)

    def update(self) -> Status:
        service = self._service
        if service is None:
            raise RuntimeError(f"{self.name}: update() before setup(context=...)")
        tracks = self.read_input("tracks")
        robot = self.read_input("robot")
        if tracks is None or robot is None:
            self.feedback_message = "no tracks or robot state yet"
            return Status.FAILURE
        obstacles = self.read_input("obstacles")
        obstacles = np.zeros((0, 2)) if obstacles is None else np.asarray(obstacles, dtype=float).reshape(-1, 2)
        now = self.clock.now()
        scene = Scene(t=robot.t, robot=robot, tracks=tuple(tracks), obstacles=obstacles)
        live = scene.track_ids
        self._note_triggers(scene)
        channel = service.channels["group"]
        channel.poll()
        group, source, fallback = self._choose(scene, live, service, now)
        if self._should_ask(now, service):
            # Ask with the group in force *now* as the previous answer: with a latency model the
            # answer just delivered this tick is the newest belief, and a reasoner with
            # hysteresis must build on it, not on the one before.
            channel.submit(scene, group if group is not None else self._group)
            self._last_ask = now
            self._want = False
            if channel.poll() is not None:  # an inline reasoner without a latency model answers at once
                group, source, fallback = self._choose(scene, live, service, now)
        self._last_ids = live
        service.note_source("group", source, fallback)
        self._set_output("stats", service.stats())
        self._set_output("scene", scene)
        self._set_output("source", source)
        if group is None:
            self.feedback_message = source
            return Status.FAILURE
        self._group = group
        self._set_output("group", group)
        self.feedback_message = f"{sorted(group.members)} from {source}"
        return Status.SUCCESS

    # -- when to ask -----------------------------------------------------------------------
    def _note_triggers(self, scene: Scene) -> None:
        """Remember a reason to ask again: ``requery`` bumped, or tracks changed near the group."""
        requery = int(self.read_input("requery", 0) or 0)
        if requery != self._last_requery or self._tracks_changed_near_group(scene):
            self._want = True
        self._last_requery = requery

    def _should_ask(self, now: float, service: ReasonerService) -> bool:
        """Ask when the channel is free and the period is up or something changed.

        A trigger that comes while a request is in flight is remembered and asked as soon
        as the channel is free, with the newest scene and the group in force *then*: a
        request queued earlier would carry a stale previous group, and a reasoner with
        hysteresis would build on the wrong belief.
        """
        if service.channels["group"].busy:
            return False
        period = self.params.period_s if self.params.period_s is not None else service.profile.period_s
        due = self._last_ask is None or now - self._last_ask >= period - 1e-9
        return due or self._want

    def _tracks_changed_near_group(self, scene: Scene) -> bool:
        """A track appeared or vanished within ``near_m`` of a member (or of the robot, at first)."""
        live = scene.track_ids
        if not self._last_ids or live == self._last_ids:
            return False
        anchors = [tr.position for tr in scene.tracks if self._group is not None and tr.id in self._group]
        anchors.append(scene.robot.position)
        anchor = np.array(anchors)
        appeared = [tr for tr in scene.tracks if tr.id not in self._last_ids]
        for tr in appeared:
            if np.min(np.linalg.norm(anchor - tr.position, axis=1)) <= self.params.near_m:
                return True
        vanished = self._last_ids - live
        return bool(self._group is not None and vanished & self._group.members)

    # -- which answer --------------------------------------------------------------------------
    def _choose(self, scene: Scene, live: frozenset[int], service: ReasonerService,
                now: float) -> tuple[Group | None, str, bool]:
        """(group, source, fallback in force) for this tick."""
        channel = service.channels["group"]
        fresh = channel.fresh(now)
        if fresh is not None:
            members = fresh.answer.group.members & live
            if members:
                self._named_t = now
                return Group(members=frozenset(members), t=fresh.answer.t), service.label, False
            why = "its members are gone"
        elif channel.last_error:
            why = channel.last_error.split(":")[0]
        else:
            why = "answer stale" if channel.latest is not None else "no answer yet"
        answer = self._fallback_answer(scene, live, service, now)
        if answer.ok and answer.group.members & live:
            self._named_t = now
            group = Group(members=frozenset(answer.group.members & live), t=scene.t)
            if not service.fallback_is_distinct:
                return group, service.label, False
            return group, f"geometric (fallback: {why})", True
        if self._group is not None and self._named_t is not None and now - self._named_t <= self.params.hold_s:
            members = self._group.members & live
            if members:
                return Group(members=frozenset(members), t=self._group.t), "held (no reasoner names a group)", True
        return None, f"group lost ({answer.error or 'no members'})", True

    def _fallback_answer(self, scene: Scene, live: frozenset[int], service: ReasonerService, now: float):
        """The geometric answer, recomputed every ``fallback_period_s`` or when the tracks change.

        The offline profile asks on the same period, so a tick on fallback costs what an
        offline tick costs instead of a full geometric pass every tick.
        """
        key = (live, self._last_requery)
        cached = self._fallback
        if cached is not None and cached[1] == key and now - cached[0] < self.params.fallback_period_s - 1e-9:
            return cached[2]
        answer = service.fallback.identify_group(scene, self._group)
        self._fallback = (now, key, answer)
        return answer

    def on_shutdown(self) -> None:
        if self._service is not None:
            self._service.close()
            self._service = None


__all__ = ["IdentifyGroup"]
