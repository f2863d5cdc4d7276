"""Injectable clocks: the only place in the project that reads the wall clock.

The runtime and every skill ask ``context.clock.now()`` instead of ``time.time()``, so a
tree runs the same in sim time (the sim's clock steps physics in ``sleep_until``), in
ROS time, or on a manual clock in tests.
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    """Seconds on some time base, and a way to wait until a time on that base."""

    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None: ...


class WallClock:
    """Monotonic wall time, starting at zero when the clock is made."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def sleep_until(self, t: float) -> None:
        delay = t - self.now()
        if delay > 0:
            time.sleep(delay)


class ManualClock:
    """A clock that moves only when told to; ``sleep_until`` jumps straight to ``t``.

    Tests use it to make time-dependent behaviour (freshness, deadlines, timeouts)
    exact and instant.
    """

    def __init__(self, t0: float = 0.0) -> None:
        self._t = float(t0)

    def now(self) -> float:
        return self._t

    def advance(self, dt: float) -> None:
        if dt < 0:
            raise ValueError(f"ManualClock.advance: dt must be >= 0, got {dt}")
        self._t += dt

    def set(self, t: float) -> None:
        if t < self._t:
            raise ValueError(f"ManualClock.set: time may not go backwards ({t} < {self._t})")
        self._t = float(t)

    def sleep_until(self, t: float) -> None:
        if t > self._t:
            self._t = float(t)
