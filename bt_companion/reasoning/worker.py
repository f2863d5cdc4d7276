"""Asynchronous reasoner requests that never block a tick.

A VLM takes 0.7-4 s to answer (paper); the tree ticks at 10-20 Hz. So a skill never calls a
VLM reasoner directly: it *submits* a question to a :class:`QuestionChannel` and, on later
ticks, *polls* it for an answer. The rules (docs/ARCHITECTURE.md, "One tick"):

- one request in flight per question; a request submitted while one is in flight waits as
  the *pending* one, and a newer submission replaces it (the newest scene wins; the
  replaced one is counted as superseded);
- a deadline per request, on the run's clock: past it the request is abandoned (its
  thread is left to finish, and its answer discarded) and counted; the channel still has
  only one request in flight, so the next one starts when that thread returns;
- answers carry the scene's time stamp and are used only while fresh
  (``now - answer.t <= max_age_s``);
- with a latency model (the sim), an answer becomes available only at
  ``submit time + sampled latency`` in sim time, however fast the backend computed it, so
  the effect of a VLM's latency on the robot is measured in sim time; a sampled latency
  beyond the deadline counts as a missed deadline, as it would on the robot.

Fast offline reasoners (the geometric one) may run *inline*: computed in ``submit`` on
the calling thread (milliseconds) and then released like any other answer. That keeps
sim runs deterministic; VLM backends always run on a worker thread.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np

from bt_companion.clock import Clock

log = logging.getLogger(__name__)

A = TypeVar("A")  # GroupAnswer or CellAnswer
_EPS = 1e-9  # clocks that add 0.1 s steps drift by ~1e-15; a release at t must happen at t
# Calls abandoned at their deadline whose threads still run (a hung server). The channel is
# freed for a new request while fewer than this many are left behind; past it the channel
# stays busy rather than pile threads onto a server that does not answer.
MAX_ABANDONED_RUNNING = 2


class LatencySampler:
    """What the channel needs from a latency model: a delay in seconds per request.

    A model may also define ``sample_for(request, rng)``: the delay for that request (the
    arguments of the reasoner call), which the channel then uses instead of ``sample``.
    """

    def sample(self, rng: np.random.Generator) -> float:  # pragma: no cover - protocol
        raise NotImplementedError


@dataclass(frozen=True)
class Delivered(Generic[A]):
    """An answer with the request it answers and when it was asked and became available."""

    answer: A
    request: tuple[Any, ...]
    submitted_t: float
    arrived_t: float

    def age(self, now: float) -> float:
        """Seconds since the scene the answer is about (the answer's ``t``)."""
        return now - self.answer.t  # type: ignore[attr-defined]


@dataclass
class ChannelStats:
    """Counts a run reports: how often the channel asked, got, lost and replaced answers."""

    submitted: int = 0
    started: int = 0
    delivered_ok: int = 0
    delivered_error: int = 0
    deadline_missed: int = 0
    superseded: int = 0
    crashed: int = 0
    latency_s: list[float] = dataclasses.field(default_factory=list)


@dataclass
class _InFlight:
    request: tuple[Any, ...]
    submitted_t: float
    deadline_t: float
    future: Future | None = None       # threaded: the running call
    result: Any = None                 # inline: the computed answer
    release_t: float | None = None     # latency model: when the answer may be used
    abandoned: bool = False


class QuestionChannel(Generic[A]):
    """One question (group or cell) of one reasoner: at most one request in flight.

    ``fn(*request)`` computes an answer (a GroupAnswer or CellAnswer, whose ``ok`` and
    ``error`` say whether it is usable). ``submit`` and ``poll`` only look at futures and
    the clock, so a tick that calls them costs microseconds whatever ``fn`` does.
    """

    def __init__(
        self,
        fn: Callable[..., A],
        clock: Clock,
        *,
        name: str,
        deadline_s: float,
        max_age_s: float,
        latency: LatencySampler | None = None,
        inline: bool = False,
        seed: int = 0,
    ) -> None:
        if deadline_s <= 0 or max_age_s <= 0:
            raise ValueError(f"{name}: deadline_s and max_age_s must be > 0")
        self.name = name
        self.deadline_s = deadline_s
        self.max_age_s = max_age_s
        self.stats = ChannelStats()
        self.last_error: str | None = None
        self._fn = fn
        self._clock = clock
        self._latency = latency
        self._inline = inline
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()
        self._in_flight: _InFlight | None = None
        self._pending: tuple[Any, ...] | None = None
        self._latest: Delivered[A] | None = None
        self._abandoned_running: list[Future[Any]] = []
        self._closed = False

    # -- asking ------------------------------------------------------------------------
    def submit(self, *request: Any) -> bool:
        """Ask ``fn(*request)``; True if it started now, False if it waits as the pending one."""
        if self._closed:
            raise RuntimeError(f"{self.name}: channel is closed")
        self.stats.submitted += 1
        self.poll()
        if self._in_flight is None:
            self._start(request)
            return True
        if self._pending is not None:
            self.stats.superseded += 1
        self._pending = request
        return False

    @property
    def busy(self) -> bool:
        """A request is in flight (possibly abandoned but still running)."""
        return self._in_flight is not None

    @property
    def has_pending(self) -> bool:
        return self._pending is not None

    def _start(self, request: tuple[Any, ...]) -> None:
        now = self._clock.now()
        job = _InFlight(request=request, submitted_t=now, deadline_t=now + self.deadline_s)
        if self._latency is not None:
            # a model that depends on what is asked (latency growing with the group's size) says so
            sample_for = getattr(self._latency, "sample_for", None)
            delay = sample_for(request, self._rng) if callable(sample_for) else self._latency.sample(self._rng)
            job.release_t = now + max(0.0, float(delay))
        self.stats.started += 1
        if self._inline:
            job.result = self._call(request)
        else:
            job.future = self._run_in_thread(request)
        self._in_flight = job

    def _run_in_thread(self, request: tuple[Any, ...]) -> Future[Any]:
        """The call on a daemon thread of its own.

        Why not a ThreadPoolExecutor: its threads are joined when the interpreter exits, so
        one HTTP call hanging on a dead server would hold the process (and the robot's
        shutdown) until it returns. A daemon thread is left behind instead.
        """
        future: Future[Any] = Future()

        def work() -> None:
            future.set_result(self._call(request))

        threading.Thread(target=work, name=f"reasoner-{self.name}", daemon=True).start()
        return future

    def _call(self, request: tuple[Any, ...]) -> Any:
        try:
            return self._fn(*request)
        except Exception as exc:  # a backend bug must not kill the worker thread silently
            log.exception("%s: reasoner raised", self.name)
            return exc

    # -- collecting ----------------------------------------------------------------------
    def poll(self) -> Delivered[A] | None:
        """Collect a finished request, enforce the deadline, start the pending one.

        Returns the answer delivered by this call (usable or not), or None.
        """
        job = self._in_flight
        if job is None:
            if self._pending is not None:
                request, self._pending = self._pending, None
                self._start(request)
            return None
        now = self._clock.now()
        computed = job.future is None or job.future.done()
        released = job.release_t is None or now >= job.release_t - _EPS
        if not job.abandoned:
            modelled_late = job.release_t is not None and job.release_t > job.deadline_t
            if now >= job.deadline_t - _EPS and (modelled_late or not (computed and released)):
                job.abandoned = True
                self.stats.deadline_missed += 1
                self.last_error = f"deadline: no answer within {self.deadline_s:.2f} s"
                log.warning("%s: %s", self.name, self.last_error)
        self._abandoned_running = [f for f in self._abandoned_running if not f.done()]
        if job.abandoned and not computed and len(self._abandoned_running) < MAX_ABANDONED_RUNNING:
            # free the channel: the hung call runs on (its answer will be dropped) and the
            # next question is asked at once, so a hung server is retried, not waited for
            assert job.future is not None
            self._abandoned_running.append(job.future)
            self._in_flight = None
            if self._pending is not None:
                request, self._pending = self._pending, None
                self._start(request)
            return None
        if not computed or (not released and not job.abandoned):
            return None
        result = job.result if job.future is None else job.future.result()
        self._in_flight = None
        delivered: Delivered[A] | None = None
        if not job.abandoned:
            delivered = self._deliver(job, result, now)
        if self._pending is not None:
            request, self._pending = self._pending, None
            self._start(request)
            # An inline reasoner with no latency model answers at once: deliver it this tick.
            if self._inline and self._latency is None:
                return self.poll() or delivered
        return delivered

    def _deliver(self, job: _InFlight, result: Any, now: float) -> Delivered[A] | None:
        if isinstance(result, Exception):
            self.stats.crashed += 1
            self.last_error = f"crashed: {type(result).__name__}: {result}"
            return None
        answer = result
        if job.release_t is not None:
            # In the sim the modelled latency is the latency, in sim time.
            answer = dataclasses.replace(answer, latency_s=job.release_t - job.submitted_t)
        delivered = Delivered(answer=answer, request=job.request, submitted_t=job.submitted_t, arrived_t=now)
        if getattr(answer, "ok", False):
            self.stats.delivered_ok += 1
            self.stats.latency_s.append(float(answer.latency_s))
            self._latest = delivered
            self.last_error = None
        else:
            self.stats.delivered_error += 1
            self.last_error = getattr(answer, "error", None) or "no answer"
        return delivered

    # -- using ----------------------------------------------------------------------------
    @property
    def latest(self) -> Delivered[A] | None:
        """The newest usable answer, however old."""
        return self._latest

    def fresh(self, now: float | None = None, max_age_s: float | None = None) -> Delivered[A] | None:
        """The newest usable answer if it is at most ``max_age_s`` old (default: the channel's), else None."""
        if self._latest is None:
            return None
        now = self._clock.now() if now is None else now
        limit = self.max_age_s if max_age_s is None else max_age_s
        return self._latest if self._latest.age(now) <= limit + _EPS else None

    def close(self) -> None:
        """Stop accepting requests; a running thread is not waited for (it is a daemon)."""
        self._closed = True
        self._pending = None
