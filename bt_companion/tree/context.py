"""The Context handed to every skill's setup: the only route from a skill to middleware."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from bt_companion.clock import Clock
from bt_companion.io import RobotIO


@dataclass
class Context:
    """What a skill may use besides its ports.

    ``io`` is the robot (sim or ROS), ``clock`` the run's time base and ``config`` the
    run configuration (e.g. ``config["reasoners"]`` profiles), so a tree file never
    holds a URL, a model name or a key. ``services`` is a per-run cache for objects
    several skills share (one reasoner worker per profile, say), keyed by name.
    ``reasoner_filter`` (a ``reasoning.service.ReasonerFilter``, default none) wraps every
    profile's reasoner and latency model when its service is made: the simulator injects
    reasoner faults through it. ``truth`` (sim only, default none) is the simulator's ground
    truth for a reasoner backend that answers from it (the ``simulated`` VLM); on a robot it
    is none, and such a backend is refused when its profile is built.
    """

    io: RobotIO | None
    clock: Clock
    config: dict[str, Any] = field(default_factory=dict)
    services: dict[str, Any] = field(default_factory=dict)
    reasoner_filter: Any = None
    truth: Any = None

    def service(self, key: str, factory: Any) -> Any:
        """Return the shared object under ``key``, making it with ``factory()`` once."""
        if key not in self.services:
            self.services[key] = factory()
        return self.services[key]
