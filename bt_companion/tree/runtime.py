"""The tick loop: a tree, a context and a rate, on whatever clock the context carries.

The loop asks the clock to ``sleep_until`` the next tick. On the wall clock that sleeps;
on the sim clock it steps the physics to that time, which is how one loop drives both a
real robot and a simulated one. Tick durations are measured with a performance counter
(they are a property of this computer, not of sim time) and an overrun is a tick that
took longer than its period.

Shutdown is unconditional: ``run`` stops every running behaviour (py_trees calls their
``terminate``) and calls every behaviour's ``shutdown`` even when a tick raised.
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from bt_companion.errors import ConfigError
from bt_companion.tree.context import Context
from bt_companion.tree.loader import LoadedTree

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TickStats:
    """Per-run timing: how long ticks took on this computer, and how often they overran."""

    ticks: int
    tick_ms_p50: float
    tick_ms_p95: float
    tick_ms_max: float
    overruns: int


class Runtime:
    """Runs a loaded tree at ``rate_hz`` on ``context.clock``; see the module docstring."""

    def __init__(self, *, tree: LoadedTree | Behaviour, context: Context, rate_hz: float = 10.0,
                 timer: Callable[[], float] = time.perf_counter) -> None:
        self.root: Behaviour = tree.root if isinstance(tree, LoadedTree) else tree
        self.tree = tree if isinstance(tree, LoadedTree) else None
        self.context = context
        self.set_rate(rate_hz)
        self._timer = timer
        self._durations: list[float] = []
        self._overruns = 0
        self._is_setup = False
        self._is_shut_down = False
        self.post_tick: list[Callable[[Runtime], None]] = []

    def set_rate(self, rate_hz: float) -> None:
        """Tick at ``rate_hz`` from the next tick on (the ROS node's ``rate_hz`` set at run time).

        ``run`` counts ticks afresh from the tick during which the rate changed, so the new
        period neither bursts (catching up on the old schedule) nor drifts.
        """
        try:
            rate = float(rate_hz)
        except (TypeError, ValueError):
            rate = math.nan
        if not (math.isfinite(rate) and rate > 0):
            raise ConfigError(f"rate_hz must be a positive number, got {rate_hz}")
        self.rate_hz = rate
        self.period_s = 1.0 / self.rate_hz

    # -- lifecycle ---------------------------------------------------------------------
    def setup(self) -> None:
        """Call every behaviour's setup(context=...) once, leaves first as py_trees does."""
        if self._is_setup:
            return
        for node in self.root.iterate():
            node.setup(context=self.context)
        self._is_setup = True

    def tick_once(self) -> Status:
        if not self._is_setup:
            self.setup()
        start = self._timer()
        self.root.tick_once()
        elapsed = self._timer() - start
        self._durations.append(elapsed)
        if elapsed > self.period_s:
            self._overruns += 1
        for hook in self.post_tick:
            hook(self)
        return self.root.status

    def run(self, *, duration_s: float | None = None, max_ticks: int | None = None,
            stop: Callable[[], bool] | None = None) -> TickStats:
        """Tick until ``duration_s`` of clock time, ``max_ticks`` or ``stop()``; then shut down."""
        clock = self.context.clock
        try:
            self.setup()
            # Tick k is due at t_base + k * period (not a running sum, which drifts by float
            # error so that a skill testing now() >= 3.0 would fire a tick late).
            t_base = clock.now()
            t_start = t_base
            k = 0
            ticks = 0
            period = self.period_s
            while True:
                if stop is not None and stop():
                    break
                if max_ticks is not None and ticks >= max_ticks:
                    break
                if duration_s is not None and clock.now() - t_start >= duration_s - 1e-9:
                    break
                self.tick_once()
                ticks += 1
                if self.period_s != period:  # set_rate during this tick: the new period counts from its due time
                    t_base, k, period = t_base + k * period, 0, self.period_s
                k += 1
                t_next = t_base + k * period
                now = clock.now()
                if now > t_next:  # fell behind: do not try to catch up with a burst of ticks
                    t_base, k = now, 0
                    t_next = now
                clock.sleep_until(t_next)
        finally:
            self.shutdown()
        return self.stats

    def shutdown(self) -> None:
        """Stop running behaviours (their terminate) and call every shutdown; idempotent."""
        if self._is_shut_down:
            return
        self._is_shut_down = True
        errors: list[str] = []
        try:
            self.root.stop(Status.INVALID)
        except Exception as exc:  # keep going: every behaviour must still get its shutdown
            errors.append(f"stop: {type(exc).__name__}: {exc}")
        for node in self.root.iterate():
            if node.status != Status.INVALID:
                try:
                    node.stop(Status.INVALID)
                except Exception as exc:
                    errors.append(f"{node.name}.stop: {type(exc).__name__}: {exc}")
        for node in self.root.iterate():
            try:
                node.shutdown()
            except Exception as exc:
                errors.append(f"{node.name}.shutdown: {type(exc).__name__}: {exc}")
        for node in self.root.iterate():
            for client in list(node.blackboards):
                with contextlib.suppress(KeyError):
                    client.unregister(clear=True)
        if self.tree is not None and self.tree.literal_client is not None:
            self.tree.literal_client.unregister(clear=True)
        for message in errors:
            log.error("shutdown: %s", message)

    def __enter__(self) -> Runtime:
        self.setup()
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()

    # -- introspection -----------------------------------------------------------------
    @property
    def stats(self) -> TickStats:
        if not self._durations:
            return TickStats(0, 0.0, 0.0, 0.0, 0)
        ms = np.asarray(self._durations) * 1e3
        return TickStats(
            ticks=len(ms),
            tick_ms_p50=float(np.percentile(ms, 50)),
            tick_ms_p95=float(np.percentile(ms, 95)),
            tick_ms_max=float(ms.max()),
            overruns=self._overruns,
        )

    @staticmethod
    def blackboard_get(key: str, default: object = None) -> object:
        """Read any blackboard key (for metrics and tests), ``default`` when it is absent."""
        storage = py_trees.blackboard.Blackboard.storage
        return storage.get(key, default)
