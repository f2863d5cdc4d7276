"""One reasoner profile at run time: its reasoner, a channel per question, the fallback, the stats.

IdentifyGroup and SelectCell share one :class:`ReasonerService` per profile (through
``Context.service``), so both questions go to the same backend object (one HTTP client, one
loaded model) and the run reports one set of numbers per profile: how many requests, the
mean latency, how long a fallback was in force and why answers were rejected. The sim's
runner reads those from the blackboard's ``/reasoner_stats``.

The fallback is always the geometric reasoner, run inline (milliseconds): when the profile's
own answer is missing or stale, the skill asks it directly on the tick.

A run may put a :class:`ReasonerFilter` in ``Context.reasoner_filter`` (the simulator does, to
inject reasoner faults: ``sim/faults.py``). It wraps the profile's reasoner and each question's
latency model once, when the service is made; the fallback is never filtered. Everything
downstream -- the worker's deadline, the parsing and validation, the skills' live checks --
treats the filtered reasoner's answers exactly as the real one's.
"""

from __future__ import annotations

import logging
from typing import Any, Protocol

from bt_companion.clock import Clock
from bt_companion.errors import ConfigError
from bt_companion.reasoning.profiles import (
    FALLBACK_BACKEND,
    MAX_SECONDS,
    ReasonerProfile,
    build_reasoner,
    fallback_profile,
    resolve_profile,
)
from bt_companion.reasoning.worker import LatencySampler, QuestionChannel

log = logging.getLogger(__name__)

QUESTIONS = ("group", "cell")


class ReasonerFilter(Protocol):
    """What a run may wrap around a profile's reasoner and latency model (see the module docstring)."""

    def reasoner(self, profile: ReasonerProfile, reasoner: Any) -> Any:
        """The reasoner the service uses instead of ``reasoner`` (or ``reasoner`` itself)."""

    def latency(self, profile: ReasonerProfile, question: str, latency: Any) -> LatencySampler | Any:
        """The latency model of ``question``'s channel instead of ``latency`` (or ``latency`` itself)."""


class _ChainedFilter:
    """Two reasoner filters in turn: the first (a replay's recorded answers), then the second (faults)."""

    def __init__(self, first: ReasonerFilter, second: ReasonerFilter) -> None:
        self.first, self.second = first, second

    def reasoner(self, profile: ReasonerProfile, reasoner: Any) -> Any:
        return self.second.reasoner(profile, self.first.reasoner(profile, reasoner))

    def latency(self, profile: ReasonerProfile, question: str, latency: Any) -> Any:
        return self.second.latency(profile, question, self.first.latency(profile, question, latency))


def chain_filters(first: ReasonerFilter | None, second: ReasonerFilter | None) -> ReasonerFilter | None:
    """One filter that applies ``first`` then ``second`` (either may be None)."""
    if first is None or second is None:
        return first if second is None else second
    return _ChainedFilter(first, second)


class ReasonerService:
    """The profile's reasoner behind two QuestionChannels, plus the geometric fallback."""

    def __init__(self, profile: ReasonerProfile, clock: Clock, reasoner: Any = None, fallback: Any = None,
                 reasoner_filter: ReasonerFilter | None = None, truth: Any = None) -> None:
        self.profile = profile
        self.clock = clock
        try:
            self.reasoner = reasoner if reasoner is not None else build_reasoner(profile, truth)
        except TypeError as exc:  # a config value of the wrong kind reached a constructor
            raise ConfigError(f"config reasoners.{profile.name}: {exc}") from None
        # The fallback is the geometric reasoner (docs/ARCHITECTURE.md); a profile of that backend is its own.
        self.is_geometric = profile.backend == FALLBACK_BACKEND
        if fallback is not None:
            self.fallback = fallback
        elif self.is_geometric:
            self.fallback = self.reasoner
        else:
            self.fallback = build_reasoner(fallback_profile())
        latency: dict[str, Any] = dict.fromkeys(QUESTIONS, profile.latency)  # a LatencySampler-like model
        if reasoner_filter is not None:  # after the fallback is chosen: the fallback is never filtered
            own = self.reasoner
            self.reasoner = reasoner_filter.reasoner(profile, self.reasoner)
            if fallback is None and self.is_geometric and self.reasoner is not own:
                # the filter (faults, a replay) wraps or replaces the profile's answers: a fallback
                # sharing the instance would remember answers (its last cell) that a replay of the
                # run never sees, so it gets an instance of its own, the same in the run and the replay
                self.fallback = build_reasoner(profile, truth)
            latency = {q: reasoner_filter.latency(profile, q, profile.latency) for q in QUESTIONS}
        common: dict[str, Any] = {
            "deadline_s": profile.deadline_s,
            # no cap unless the profile sets one: each question has its own age limit (asking.Question)
            "max_age_s": profile.max_age_s if profile.max_age_s is not None else MAX_SECONDS,
            "inline": profile.inline,
        }
        self.channels: dict[str, QuestionChannel] = {
            "group": QuestionChannel(self.reasoner.identify_group, clock, name=f"{profile.name}/group",
                                     seed=profile.seed, latency=latency["group"], **common),
            "cell": QuestionChannel(self.reasoner.select_cell, clock, name=f"{profile.name}/cell",
                                    seed=profile.seed + 1, latency=latency["cell"], **common),
        }
        self.sources: dict[str, str] = {}
        self._fallback_flags: dict[str, bool] = {}
        self._last_t: float | None = None
        self.fallback_s = 0.0
        if profile.resolved_from:
            log.info("reasoner '%s' runs as %s", profile.name, profile.resolved_from)

    @classmethod
    def for_context(cls, context: Any, name: str) -> ReasonerService:
        """The run's shared service for profile ``name`` (made on first use)."""
        def make() -> ReasonerService:
            return cls(resolve_profile(context.config, name), context.clock,
                       reasoner_filter=getattr(context, "reasoner_filter", None),
                       truth=getattr(context, "truth", None))

        return context.service(f"reasoner:{name}", make)

    @property
    def fallback_is_distinct(self) -> bool:
        """False for a plain geometric profile: its "fallback" is the same reasoner, so not a fallback."""
        return not (self.is_geometric and self.profile.latency is None and self.reasoner is self.fallback)

    @property
    def default_period_s(self) -> float:
        """How often a question is re-asked when its skill sets no ``period_s``."""
        return self.profile.period_s

    @property
    def label(self) -> str:
        """What a skill writes as its source when the profile's own answer is used."""
        return f"{self.profile.name}:{self.profile.backend}"

    def note_source(self, question: str, source: str, fallback: bool) -> None:
        """Record which answer a question used this tick; accumulates ``fallback_s``.

        Time counts as fallback time while at least one question runs on a fallback, so
        two questions on fallback at once are not counted twice.
        """
        now = self.clock.now()
        if self._last_t is not None and now > self._last_t and any(self._fallback_flags.values()):
            self.fallback_s += now - self._last_t
        if self._last_t is None or now > self._last_t:
            self._last_t = now
        if self.sources.get(question) != source:
            log.info("%s %s answer: %s", self.profile.name, question, source)
        self.sources[question] = source
        self._fallback_flags[question] = fallback

    def stats(self) -> dict[str, Any]:
        """The numbers a run reports (docs/ARCHITECTURE.md metrics: reasoner_calls, reasoner_latency_s, fallback_s)."""
        latencies = [x for ch in self.channels.values() for x in ch.stats.latency_s]
        rejections = getattr(self.reasoner, "rejections", None)
        return {
            "profile": self.profile.name,
            "backend": self.profile.backend,
            "calls": sum(ch.stats.started for ch in self.channels.values()),
            "latency_s": (sum(latencies) / len(latencies)) if latencies else None,
            "fallback_s": self.fallback_s,
            "sources": dict(self.sources),
            "fallback": {q: flag for q, flag in self._fallback_flags.items() if flag},
            "deadline_missed": sum(ch.stats.deadline_missed for ch in self.channels.values()),
            "superseded": sum(ch.stats.superseded for ch in self.channels.values()),
            "rejected": rejections.counts if rejections is not None else {},
            "last_error": {q: ch.last_error for q, ch in self.channels.items() if ch.last_error},
            "prompt_version": {q: getattr(ch.latest.answer, "prompt_version", "")
                               for q, ch in self.channels.items() if ch.latest is not None},
        }

    def close(self) -> None:
        for ch in self.channels.values():
            ch.close()
        backend = getattr(getattr(self.reasoner, "backend", None), "close", None)
        if callable(backend):
            backend()
