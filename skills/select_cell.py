"""SelectCell: choose the cell of the interaction space to walk in, with fallbacks."""

from __future__ import annotations

from py_trees.ports import PortInformation

from bt_companion.model import Cell, Goal, Group, Scene
from bt_companion.reasoning.asking import Choice
from bt_companion.reasoning.questions import CellQuestion, CellTick, walk_yaw
from bt_companion.space import InteractionSpace
from bt_companion.tree.reasoner_skill import ReasonerSkill


class SelectCell(ReasonerSkill):
    """Pick the companion cell: the reasoner's answer while fresh -> geometric reasoner -> FAILURE.

    The reasoner is asked without blocking, on a period and whenever the group changes
    (or ``requery`` is bumped). Its (row, col) is used while fresh, if it was asked about
    the same group, and if that cell is in the grid and safe *now*: the grid moves with
    the group, so the centre is taken from the live grid, and if the grid changed shape
    since, the cell at the same place relative to the group is used. Else the
    geometric reasoner answers on the tick. If it finds no safe cell either, the skill fails
    so that a FixedCell sibling (in a Selector) takes over. ``source`` on the blackboard
    says which is in force. The rules are ``reasoning.questions.CellQuestion``.
    """

    QUESTION = CellQuestion
    INPUT_PORTS = {
        "space": PortInformation(data_type=InteractionSpace, required=True,
                                 description="the group's interaction space"),
        "group": PortInformation(data_type=Group, required=True, description="the companion group"),
        **ReasonerSkill.INPUT_PORTS,
    }
    OUTPUT_PORTS = {
        "goal": PortInformation(data_type=Goal, required=True, description="where to walk (the cell's centre)"),
        "cell": PortInformation(data_type=Cell, required=False, description="the chosen cell"),
        **ReasonerSkill.OUTPUT_PORTS,
    }

    def tick_inputs(self, scene: Scene) -> CellTick | str:
        space = self.read_input("space")
        group = self.read_input("group")
        if space is None or group is None:
            return "no space, group, tracks or robot yet"
        return CellTick(scene=scene, group=group, space=space)

    def publish(self, scene: Scene, tick: CellTick, choice: Choice[Cell]) -> None:
        cell = choice.value
        if cell is None:
            return
        self._set_output("cell", cell)
        vx, vy = tick.space.velocity  # the cell moves with the group
        self._set_output("goal", Goal(x=cell.x, y=cell.y, yaw=walk_yaw(scene, tick.group), t=self.clock.now(),
                                      source=choice.source, vx=vx, vy=vy))
        self.feedback_message = f"cell (row {cell.row}, col {cell.col}) from {choice.source}"


__all__ = ["SelectCell"]
