"""RobotIO and Clock for the simulator: the same tree runs here and on ROS.

``SimIO.read()`` returns the newest sensor frame of the simulation without stepping it;
``SimIO.command()`` hands the velocity to the simulated base, stamped with sim time.
``SimClock.sleep_until(t)`` is where simulated time passes: it steps the physics up to t, so
the tree runtime's loop (tick, then sleep until the next tick time) drives the simulation
in sim time, as fast as the computer allows.

Behind the command gate (``bt_companion.control.gate``), as on the robot:
``io = gate_io(SimIO(sim), config, SimClock(sim))`` goes into the Context and
``runtime.post_tick.append(io.post_tick)`` applies the command timeout; the simulated base
then gets only what the gate let through (its own clipping stays, as a real base's does).
"""

from __future__ import annotations

from bt_companion.io import SensorFrame
from bt_companion.model import VelocityCommand
from bt_companion.sim.simulation import Simulation


class SimIO:
    """The simulator behind the RobotIO protocol."""

    def __init__(self, sim: Simulation) -> None:
        self.sim = sim
        self.last_command: VelocityCommand = VelocityCommand.zero()
        self.reads = 0

    def read(self) -> SensorFrame:
        self.reads += 1
        return self.sim.sensor_frame()

    def command(self, cmd: VelocityCommand) -> None:
        self.last_command = cmd
        self.sim.robot.command(cmd, self.sim.t)


class SimClock:
    """Sim time; ``sleep_until(t)`` steps the simulation's physics up to t."""

    def __init__(self, sim: Simulation) -> None:
        self.sim = sim

    def now(self) -> float:
        return self.sim.t

    def sleep_until(self, t: float) -> None:
        self.sim.advance_to(t)
