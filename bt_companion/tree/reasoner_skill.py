"""The base of skills that ask a reasoner (IdentifyGroup, SelectCell, and any new question).

In the manner of Nav2's ``BtActionNode`` and BehaviorTree.CPP's ``StatefulActionNode``: the
base holds the ports and parameters every such skill shares, the reasoner service from the
run context and its shutdown, and the tick's outline (read the common inputs, build the
scene, let the core :class:`~bt_companion.reasoning.asking.Question` take its step, write the
source and stats). A subclass names its question and config class, reads its own inputs into
the question's tick inputs, and publishes the value. The rules themselves -- when to ask,
which answer is in force, the fallbacks -- are in ``reasoning/asking.py`` and
``reasoning/questions.py``, tested without py_trees.
"""

from __future__ import annotations

from abc import abstractmethod
from typing import Any, ClassVar

import numpy as np
import py_trees
from py_trees.ports import PortInformation

from bt_companion.decisions import log_of
from bt_companion.model import RobotState, Scene
from bt_companion.reasoning.asking import AskConfig, Choice, Question
from bt_companion.reasoning.service import ReasonerService
from bt_companion.tree.context import Context
from bt_companion.tree.skill import Param, Skill, config_from, params_from

Status = py_trees.common.Status


class ReasonerSkill(Skill):
    """Ask a reasoner without blocking; the answer in force, its source and the stats out."""

    QUESTION: ClassVar[type[Question[Any, Any]]]
    CONFIG: ClassVar[type[AskConfig]] = AskConfig

    INPUT_PORTS = {
        "tracks": PortInformation(data_type=tuple, required=True, description="tracked people (model.Track)"),
        "robot": PortInformation(data_type=RobotState, required=True, description="robot state in odom"),
        "obstacles": PortInformation(data_type=np.ndarray, required=False,
                                     description="(K, 2) obstacle points in odom"),
        "requery": PortInformation(data_type=int, required=False, default_value=0,
                                   description="a change asks the reasoner again at once"),
    }
    OUTPUT_PORTS = {
        "source": PortInformation(data_type=str, required=False, description="which answer is in force"),
        "stats": PortInformation(data_type=dict, required=False,
                                 description="reasoner stats (calls, latency_s, fallback_s, rejections)"),
    }
    PARAMETERS: ClassVar[dict[str, Param]] = {
        "reasoner": Param(str, default="vlm", description="reasoner profile from the run config's 'reasoners'"),
        **params_from(AskConfig),
    }

    def __init__(self, name: str | None = None, **params: Any) -> None:
        super().__init__(name=name, **params)
        # built at load time, so a bad value is a tree error (file:line), never a tick's
        self.question = self.QUESTION(config_from(self.CONFIG, self.params))
        self._service: ReasonerService | None = None

    def on_setup(self, context: Context) -> None:
        self._service = ReasonerService.for_context(context, self.params.reasoner)
        self.question.decisions = log_of(context.services)
        self.question.profile = self.params.reasoner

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
        scene = Scene(t=robot.t, robot=robot, tracks=tuple(tracks), obstacles=obstacles)
        tick = self.tick_inputs(scene)
        if isinstance(tick, str):
            self.feedback_message = tick
            return Status.FAILURE
        choice = self.question.step(service, tick, int(self.read_input("requery", 0) or 0), self.clock.now())
        self._set_output("stats", service.stats())
        self._set_output("source", choice.source)
        self.publish(scene, tick, choice)
        if choice.value is None:
            self.feedback_message = choice.source
            return Status.FAILURE
        return Status.SUCCESS

    @abstractmethod
    def tick_inputs(self, scene: Scene) -> Any:
        """The question's inputs for this tick, or a string saying what is missing."""

    @abstractmethod
    def publish(self, scene: Scene, tick: Any, choice: Choice[Any]) -> None:
        """Write the outputs for this tick's choice (its value may be None: nothing named one)."""

    def on_shutdown(self) -> None:
        if self._service is not None:
            self._service.close()
            self._service = None


__all__ = ["ReasonerSkill"]
