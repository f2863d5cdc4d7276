"""IdentifyGroup: keep the companion group current, from the reasoner or its geometric fallback."""

from __future__ import annotations

import logging
from typing import Any

import py_trees
from py_trees.ports import PortInformation

from bt_companion.model import Group, Scene
from bt_companion.reasoning.asking import Choice
from bt_companion.reasoning.questions import GroupQuestion, GroupQuestionConfig, GroupTick
from bt_companion.tree.context import Context
from bt_companion.tree.reasoner_skill import ReasonerSkill
from bt_companion.tree.skill import Param, params_from

Status = py_trees.common.Status
log = logging.getLogger(__name__)  # stderr through logging: stdout stays the commands' output
FROZEN_SOURCE = "frozen"


class IdentifyGroup(ReasonerSkill):
    """Who is the companion group: the reasoner's answer while fresh, else the geometric reasoner's.

    The reasoner (a profile from the run config, ``vlm`` by default) is asked without
    blocking: on a period, at once when a track appears or vanishes near the group, and
    when ``requery`` changes (CheckMembershipChange bumps it). Its answer is used while it
    is fresh and its members are live tracks; otherwise the geometric reasoner answers on
    the tick. If neither can name a group, the last group (its live members) is held for
    ``hold_s``; after that the skill fails: the group is lost. ``source`` says which answer
    is in force (``vlm:openai``, ``geometric (fallback: ...)``, ``held``). The rules are
    ``reasoning.questions.GroupQuestion``.

    ``freeze: true`` is the ablation without group detection
    (``trees/companion_no_group_detection.yaml``): the first group any answer names is kept
    for the rest of the run, and the reasoner is never asked again. Each tick the group is
    those IDs that are still tracked (``source`` ``frozen``): a member who walks away stays
    in it while tracked, a newcomer is never added, and when none of them is tracked the
    group is lost (FAILURE). ``requery`` is ignored once frozen.
    """

    QUESTION = GroupQuestion
    CONFIG = GroupQuestionConfig
    INPUT_PORTS = dict(ReasonerSkill.INPUT_PORTS)
    OUTPUT_PORTS = {
        "group": PortInformation(data_type=Group, required=True, description="the believed companion group"),
        "scene": PortInformation(data_type=Scene, required=False, description="the scene the group is about"),
        **ReasonerSkill.OUTPUT_PORTS,
    }
    PARAMETERS = {**ReasonerSkill.PARAMETERS,
                  **params_from(GroupQuestionConfig, only=("near_m", "hold_s", "check_evidence")),
                  "freeze": Param(bool, default=False,
                                  description="keep the first group named for the whole run and never ask "
                                              "again (the ablation without group detection)")}

    def __init__(self, name: str | None = None, **params: Any) -> None:
        super().__init__(name=name, **params)
        self.frozen: frozenset[int] | None = None  # with ``freeze``: the IDs of the first group named
        self._published: Group | None = None  # the group this tick's question step put in force

    def on_setup(self, context: Context) -> None:
        super().on_setup(context)
        self.frozen = None  # a new run identifies its group afresh

    def update(self) -> Status:
        if self.frozen is not None:
            return self._frozen_update()
        self._published = None
        status = super().update()
        if self.params.freeze and status == Status.SUCCESS and self._published is not None \
                and self._published.members:
            self.frozen = frozenset(self._published.members)
            log.info(f"{self.name}: group frozen at {sorted(self.frozen)}")
        return status

    def _frozen_update(self) -> Status:
        """Once frozen: the frozen IDs that are still tracked, without asking anyone."""
        tracks = self.read_input("tracks")
        robot = self.read_input("robot")
        if tracks is None or robot is None:
            self.feedback_message = "no tracks or robot state yet"
            return Status.FAILURE
        frozen = self.frozen or frozenset()
        live = frozenset(tr.id for tr in tracks) & frozen
        if self._service is not None:
            self._set_output("stats", self._service.stats())
        if not live:
            self._set_output("source", f"{FROZEN_SOURCE}: group lost")
            self.feedback_message = f"group lost (none of the frozen {sorted(frozen)} is tracked)"
            return Status.FAILURE
        self._set_output("source", FROZEN_SOURCE)
        self._set_output("group", Group(members=live, t=robot.t))
        self.feedback_message = f"{sorted(live)} frozen"
        return Status.SUCCESS

    def tick_inputs(self, scene: Scene) -> GroupTick:
        return GroupTick(scene=scene)

    def publish(self, scene: Scene, tick: Any, choice: Choice[Group]) -> None:
        self._set_output("scene", scene)
        self._published = choice.value
        if choice.value is not None:
            self._set_output("group", choice.value)
            self.feedback_message = f"{sorted(choice.value.members)} from {choice.source}"


__all__ = ["IdentifyGroup"]
