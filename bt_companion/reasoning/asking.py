"""When to ask a reasoner, and which answer to use: the rules every reasoner question follows.

A question (who is the group, which cell to walk in) goes to the profile's reasoner through a
non-blocking :class:`~bt_companion.reasoning.worker.QuestionChannel`. Each tick the same steps
run, in the manner of Nav2's ``BtActionNode`` (send the goal, poll for the result, fall back
on failure), written once here so the rules are tested without py_trees:

1. collect what arrived (``poll``);
2. note reasons to ask again (``requery`` bumped, a change the question cares about);
3. choose the answer in force: the reasoner's while fresh and still valid against the live
   scene -> the geometric fallback (cached for ``fallback_period_s``) -> what the question
   does when neither names one (hold the last group a while; fail so a FixedCell takes over);
4. ask when the channel is free and the period is up or a trigger is pending, with the answer
   in force *now* as the previous one (a reasoner with hysteresis must build on the newest
   belief), and re-choose if an inline reasoner answered at once;
5. record which source is in force (the service accumulates ``fallback_s``).

A question subclass fills in only what differs: what it asks with, how a fresh answer is
checked against the live scene, how the fallback answer becomes a value, and what happens
when there is none. The concrete questions are in ``reasoning/questions.py``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Generic, Protocol, TypeVar

from bt_companion.decisions import DecisionLog, NullDecisionLog
from bt_companion.reasoning.worker import Delivered, QuestionChannel
from bt_companion.settings import check_settings, setting

T = TypeVar("T")  # the value a question yields: Group or Cell
In = TypeVar("In")  # the per-tick inputs of a question
K = TypeVar("K")
V = TypeVar("V")

#: The age limit of a plain geometric profile's own answers (it answers every period, at once).
OWN_MAX_AGE_S = 5.0
PERIOD_EPS_S = 1e-9  # clocks that add 0.1 s steps drift by ~1e-15; "period is up" must hold at the period


class ServiceLike(Protocol):
    """What a question needs from a ``ReasonerService``: channels, the fallback, the bookkeeping."""

    channels: dict[str, QuestionChannel[Any]]
    fallback: Any

    @property
    def label(self) -> str: ...

    @property
    def fallback_is_distinct(self) -> bool: ...

    @property
    def default_period_s(self) -> float: ...

    def note_source(self, question: str, source: str, fallback: bool) -> None: ...


@dataclass(frozen=True)
class AskConfig:
    """The knobs every question shares (tree parameters of every reasoner skill)."""

    period_s: float | None = setting(None, "re-ask this often (default: the profile's period_s)", minimum=0.0)
    max_age_s: float | None = setting(None, "use an answer until it is this old (default: the question's own, "
                                            "30 s for the group, 10 s for the cell; a profile's max_age_s caps it)",
                                      above=0.0)
    fallback_period_s: float = setting(0.5, "recompute the geometric fallback this often while in force",
                                       minimum=0.0)
    forecast_s: float | None = setting(
        0.0, "ask about the scene this far ahead (s), since the answer comes that late: the group walks on "
             "in formation, everyone else and the robot at their velocities (0, the default: the scene as it "
             "is; null: the median delay of the last answers; only questions about a place forecast, and "
             "never for the geometric reasoner itself)",
        minimum=0.0, maximum=10.0)

    def __post_init__(self) -> None:
        check_settings(self)


@dataclass(frozen=True)
class Rejected:
    """Why an answer cannot be used this tick (it becomes part of the ``source`` text)."""

    reason: str


@dataclass(frozen=True)
class Choice(Generic[T]):
    """The answer in force this tick: the value (None: nobody can name one), its source, fallback or not."""

    value: T | None
    source: str
    fallback: bool


#: The latencies the forecast horizon is the median of, and its cap (s): a reasoner slower than
#: that answers about a scene a constant-velocity forecast cannot foresee anyway.
FORECAST_SAMPLES, FORECAST_MAX_S = 5, 5.0


class AskSchedule:
    """Ask on a period, and as soon as the channel is free after a trigger.

    A trigger that comes while a request is in flight is remembered and asked when the
    channel is free, with the newest scene and the answer in force *then*: a request queued
    earlier would carry a stale previous answer.
    """

    def __init__(self, period_s: float | None) -> None:
        self.period_s = period_s
        self.last_ask: float | None = None
        self.wanted = False

    def trigger(self) -> None:
        self.wanted = True

    def due(self, now: float, default_period_s: float, busy: bool) -> bool:
        if busy:
            return False
        period = self.period_s if self.period_s is not None else default_period_s
        period_up = self.last_ask is None or now - self.last_ask >= period - PERIOD_EPS_S
        return period_up or self.wanted

    def asked(self, now: float) -> None:
        self.last_ask = now
        self.wanted = False


class TimedCache(Generic[K, V]):
    """One value kept for ``period_s`` under a key; a new key, the period or ``valid`` refreshes it.

    Why: the geometric fallback costs a few ms; recomputing it every tick while it is in
    force would make a tick on fallback dearer than an offline tick, which asks on a period.
    """

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self._entry: tuple[float, K, V] | None = None

    def get(self, key: K, now: float, make: Callable[[], V], valid: Callable[[V], bool] = lambda _v: True) -> V:
        entry = self._entry
        if entry is not None and entry[1] == key and now - entry[0] < self.period_s - PERIOD_EPS_S \
                and valid(entry[2]):
            return entry[2]
        value = make()
        self._entry = (now, key, value)
        return value


def why_no_answer(channel: QuestionChannel[Any]) -> str:
    """Why the channel has no fresh answer: the last error's kind, stale, or none yet."""
    if channel.last_error:
        return channel.last_error.split(":")[0]
    return "answer stale" if channel.latest is not None else "no answer yet"


class Question(ABC, Generic[In, T]):
    """The rules for one question (see the module docstring); a subclass per question."""

    name: ClassVar[str]  # the service's channel: "group" or "cell"
    #: How long another reasoner's (a VLM's) answer stays usable unless the skill sets
    #: ``max_age_s``: what the question is about decides it (who is in the group changes slowly;
    #: where to stand, with the formation). The geometric reasoner's own answers, asked every
    #: period and answered at once, keep :data:`OWN_MAX_AGE_S`.
    default_max_age_s: ClassVar[float] = 10.0

    def __init__(self, config: AskConfig) -> None:
        self.config = config
        self.schedule = AskSchedule(config.period_s)
        self.fallback_cache: TimedCache[Any, Any] = TimedCache(config.fallback_period_s)
        self.previous: T | None = None  # the last value in force
        self.decisions: DecisionLog = NullDecisionLog()  # the run's log (set by the skill at setup)
        self.profile = ""  # the reasoner profile asked, for the log
        self.now = 0.0  # the clock at the current step
        self._last_requery = 0
        self.distinct = True  # the answers come from another reasoner than the fallback (set each step)
        self._fallback_on: bool | None = None
        self._logged_error: str | None = None
        self.delays: deque[float] = deque(maxlen=FORECAST_SAMPLES)  # ask-to-tick delays of the last answers

    # -- the steps, written once ----------------------------------------------------------
    def step(self, service: ServiceLike, tick: In, requery: int, now: float) -> Choice[T]:
        """One tick of the question: poll, note triggers, choose, maybe ask, record the source."""
        self.now = now
        self.distinct = service.fallback_is_distinct
        channel = service.channels[self.name]
        self._collect(channel, channel.poll())
        if requery != self._last_requery or self.changed(tick):
            self.schedule.trigger()
        self._last_requery = requery
        choice = self.choose(service, tick, now)
        if self.schedule.due(now, service.default_period_s, channel.busy):
            ahead = self.forecast_horizon_s() if self.distinct else 0.0
            asked = self.forecast(tick, ahead) if ahead > 0.0 else tick
            channel.submit(*self.request(asked, choice.value if choice.value is not None else self.previous))
            self.schedule.asked(now)
            self.on_asked(tick)
            self.decisions.record(now, "ask", question=self.name, profile=self.profile, scene_t=self.scene_t(asked),
                                  **({"forecast_s": round(ahead, 3)} if asked is not tick else {}))
            if self._collect(channel, channel.poll()):  # an inline reasoner without a latency model answers at once
                choice = self.choose(service, tick, now)
        service.note_source(self.name, choice.source, choice.fallback)
        if choice.fallback != self._fallback_on and (choice.fallback or self._fallback_on is not None):
            self.decisions.record(now, "fallback_on" if choice.fallback else "fallback_off", question=self.name,
                                  source=choice.source)
        self._fallback_on = choice.fallback
        self.on_tick_done(tick, choice)
        if choice.value is not None:
            self.previous = choice.value
        return choice

    def choose(self, service: ServiceLike, tick: In, now: float) -> Choice[T]:
        """The reasoner's answer while fresh and valid -> the geometric fallback -> ``when_none``."""
        channel = service.channels[self.name]
        fresh = channel.fresh(now, self.max_age_s(channel))
        if fresh is not None:
            verdict = self.accept(fresh, tick)
            if not isinstance(verdict, Rejected):
                self.on_named(now)
                return Choice(verdict, service.label, False)
            why = verdict.reason
        else:
            why = why_no_answer(channel)
        answer = self.fallback_cache.get(self.fallback_key(tick), now,
                                         lambda: self.ask_fallback(service.fallback, tick),
                                         lambda cached: self.fallback_still_valid(cached, tick))
        value = self.accept_fallback(answer, tick)
        if isinstance(value, Rejected):
            return self.when_none(tick, now, value.reason)
        self.on_named(now)
        if not service.fallback_is_distinct:  # a plain geometric profile: its own answer, not a fallback
            return Choice(value, service.label, False)
        return Choice(value, f"geometric (fallback: {why})", True)

    def max_age_s(self, channel: QuestionChannel[Any]) -> float:
        """The age limit of this question's answers: its own (or the skill's), capped by the profile's."""
        default = self.default_max_age_s if self.distinct else OWN_MAX_AGE_S
        own = self.config.max_age_s if self.config.max_age_s is not None else default
        return min(own, channel.max_age_s)

    def _collect(self, channel: QuestionChannel[Any], delivered: Delivered[Any] | None) -> bool:
        """Log what a poll brought (an answer, or why none came); True if an answer was delivered."""
        if delivered is not None:
            self.delays.append(self.now - delivered.submitted_t)
            answer = delivered.answer
            if getattr(answer, "ok", False):
                self.decisions.record(self.now, "answer", question=self.name, backend=getattr(answer, "backend", ""),
                                      latency_s=getattr(answer, "latency_s", None), scene_t=answer.t,
                                      reasoning=getattr(answer, "reasoning", ""), **self.describe_answer(answer))
            else:
                self.decisions.record(self.now, "reject", question=self.name,
                                      reason=getattr(answer, "error", None) or "no answer")
            self._logged_error = channel.last_error  # said once, not again while it stands
            return True
        error = channel.last_error
        if error and error != self._logged_error:
            self.decisions.record(self.now, "reject", question=self.name, reason=error)
        self._logged_error = error
        return False

    def describe_answer(self, answer: Any) -> dict[str, Any]:
        """The answer's content for the log (default: nothing beyond the common fields)."""
        return {}

    def scene_t(self, tick: In) -> float | None:
        """The time of the scene asked about, for the log."""
        scene = getattr(tick, "scene", None)
        return getattr(scene, "t", None)

    def forecast_horizon_s(self) -> float:
        """How far ahead to ask: the configured ``forecast_s``; with ``forecast_s: null`` the median
        delay of the last answers from asking to the tick that took them in (0 before the first one:
        nothing is known about the reasoner's latency yet), measured at ticks, so that a replay,
        whose answers come at the recorded ticks, forecasts alike.

        Off by default: with the flash preset on s1-s5 (LiDAR, 20 seeds) it raised the share of
        ticks a VLM steered in the s2 passage (0.71 -> 0.76, higher in 13 of 20 seeds) and left s3
        as it was, but s4 lagged in 4 of 20 episodes with it and in none without (measured
        2026-12-18; the path lookahead, ``CellParams.path_lookahead_s``, is the other way tried to
        keep answers about a passage valid, and is off by default too).
        """
        if self.config.forecast_s is not None:
            return self.config.forecast_s
        recent = sorted(self.delays)
        return min(recent[len(recent) // 2], FORECAST_MAX_S) if recent else 0.0

    # -- what a question fills in ---------------------------------------------------------
    def forecast(self, tick: In, ahead_s: float) -> In:
        """The inputs as they will be ``ahead_s`` from now, to ask about (default: as they are:
        who is in a group does not change by walking on)."""
        return tick

    def changed(self, tick: In) -> bool:
        """A reason to ask again at once besides ``requery`` (default: none)."""
        return False

    @abstractmethod
    def request(self, tick: In, in_force: T | None) -> tuple[Any, ...]:
        """The arguments of the reasoner call, with the value in force as the previous answer."""

    def on_asked(self, tick: In) -> None:
        """Remember what was asked about (default: nothing)."""

    @abstractmethod
    def accept(self, fresh: Delivered[Any], tick: In) -> T | Rejected:
        """The fresh answer as a value valid in the live scene, or why not."""

    @abstractmethod
    def fallback_key(self, tick: In) -> Any:
        """What the cached fallback answer depends on; a new key recomputes it."""

    @abstractmethod
    def ask_fallback(self, fallback: Any, tick: In) -> Any:
        """Ask the geometric reasoner directly (inline, milliseconds)."""

    def fallback_still_valid(self, answer: Any, tick: In) -> bool:
        """Whether a cached fallback answer may still be used (default: yes)."""
        return True

    @abstractmethod
    def accept_fallback(self, answer: Any, tick: In) -> T | Rejected:
        """The fallback answer as a value, or why there is none."""

    @abstractmethod
    def when_none(self, tick: In, now: float, why: str) -> Choice[T]:
        """What is in force when neither the reasoner nor the fallback names a value."""

    def on_named(self, now: float) -> None:
        """A reasoner or the fallback named a value this tick (default: nothing)."""

    def on_tick_done(self, tick: In, choice: Choice[T]) -> None:
        """After the tick's choice (default: nothing)."""


__all__ = ["AskConfig", "AskSchedule", "Choice", "Question", "Rejected", "ServiceLike", "TimedCache",
           "why_no_answer"]
