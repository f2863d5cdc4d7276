"""Small skills and a fake robot used by the tree-engine tests (not registered anywhere)."""

from __future__ import annotations

from py_trees.common import Status
from py_trees.ports import PortInformation

from bt_companion.io import SensorFrame
from bt_companion.model import RobotState, VelocityCommand
from bt_companion.tree.registry import SkillRegistry
from bt_companion.tree.skill import Param, Skill


class Produce(Skill):
    """Write a number (the tick count times ``step``) to its output."""

    INPUT_PORTS: dict[str, PortInformation] = {}
    OUTPUT_PORTS = {"value": PortInformation(data_type=float, required=True, description="the number")}
    PARAMETERS = {"step": Param(float, default=1.0, description="increment per tick")}

    def on_setup(self, context) -> None:
        self.count = 0

    def update(self) -> Status:
        self.count += 1
        self._set_output("value", self.count * self.params.step)
        return Status.SUCCESS


class Scale(Skill):
    """Multiply its input by ``gain`` (a port, literal or key) into its output."""

    INPUT_PORTS = {
        "value": PortInformation(data_type=float, required=True, description="input"),
        "gain": PortInformation(data_type=float, required=False, default_value=1.0, description="factor"),
    }
    OUTPUT_PORTS = {"result": PortInformation(data_type=float, required=True, description="value * gain")}
    PARAMETERS = {"offset": Param(float, default=0.0, description="added after scaling"),
                  "reasoner": Param(str, default="offline", description="a name, to test did-you-mean")}

    def update(self) -> Status:
        value = self.read_input("value")
        if value is None:
            return Status.FAILURE
        self._set_output("result", value * self.get_input("gain") + self.params.offset)
        return Status.SUCCESS


class WriteText(Skill):
    """Write a string (for port type mismatch tests)."""

    INPUT_PORTS: dict[str, PortInformation] = {}
    OUTPUT_PORTS = {"text": PortInformation(data_type=str, required=True, description="a string")}
    PARAMETERS = {}

    def update(self) -> Status:
        self._set_output("text", "hello")
        return Status.SUCCESS


class Lifecycle(Skill):
    """Record lifecycle calls in a class-level log; optionally raise or keep running."""

    INPUT_PORTS: dict[str, PortInformation] = {}
    OUTPUT_PORTS: dict[str, PortInformation] = {}
    PARAMETERS = {"mode": Param(str, default="running", choices=("running", "raise", "success"),
                                description="what update does")}
    calls: list[tuple[str, str]] = []

    def initialise(self) -> None:
        Lifecycle.calls.append((self.name, "initialise"))

    def update(self) -> Status:
        if self.params.mode == "raise":
            raise RuntimeError("boom in update")
        return Status.RUNNING if self.params.mode == "running" else Status.SUCCESS

    def terminate(self, new_status: Status) -> None:
        Lifecycle.calls.append((self.name, f"terminate:{new_status.value}"))

    def on_shutdown(self) -> None:
        Lifecycle.calls.append((self.name, "shutdown"))


class FakeRobot:
    """A RobotIO that records commands and serves a fixed frame stamped by a clock."""

    def __init__(self, clock) -> None:
        self.clock = clock
        self.commands: list[VelocityCommand] = []

    def read(self) -> SensorFrame:
        t = self.clock.now()
        return SensorFrame(t=t, robot=RobotState(t=t, x=0.0, y=0.0, yaw=0.0), mode="oracle", tracks=())

    def command(self, cmd: VelocityCommand) -> None:
        self.commands.append(cmd)


def registry_with_test_skills() -> SkillRegistry:
    """The installed skills plus the test skills above."""
    registry = SkillRegistry.from_entry_points()
    extra = SkillRegistry.from_classes({"Produce": Produce, "Scale": Scale, "WriteText": WriteText,
                                        "Lifecycle": Lifecycle})
    registry.extend(extra)
    return registry
