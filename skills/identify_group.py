"""IdentifyGroup: keep the companion group current, from the reasoner or its geometric fallback."""

from __future__ import annotations

from typing import Any

from py_trees.ports import PortInformation

from bt_companion.model import Group, Scene
from bt_companion.reasoning.asking import Choice
from bt_companion.reasoning.questions import GroupQuestion, GroupQuestionConfig, GroupTick
from bt_companion.tree.reasoner_skill import ReasonerSkill
from bt_companion.tree.skill import params_from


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
                  **params_from(GroupQuestionConfig, only=("near_m", "hold_s", "check_evidence"))}

    def tick_inputs(self, scene: Scene) -> GroupTick:
        return GroupTick(scene=scene)

    def publish(self, scene: Scene, tick: Any, choice: Choice[Group]) -> None:
        self._set_output("scene", scene)
        if choice.value is not None:
            self._set_output("group", choice.value)
            self.feedback_message = f"{sorted(choice.value.members)} from {choice.source}"


__all__ = ["IdentifyGroup"]
