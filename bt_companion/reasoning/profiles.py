"""Reasoner profiles: the run config's ``reasoners:`` mapping, resolved and built.

A skill's ``reasoner:`` parameter names a profile (``vlm``, ``local``, ``offline``), so a
tree never holds a URL, a model name or a key (docs/ARCHITECTURE.md, Reasoners contract)::

    reasoners:
      vlm:     {backend: openai, base_url: "https://...", model: gemini-2.5-flash-lite,
                api_key_env: GEMINI_API_KEY, timeout_s: 2.5}
      local:   {backend: openai, base_url: "http://127.0.0.1:8000/v1", model: Qwen/Qwen2.5-VL-7B-Instruct}
      offline: {backend: geometric}

With no ``reasoners:`` section, ``vlm`` resolves to ``offline`` (the geometric reasoner)
and says so once in the log: the project runs offline by default.

A profile's ``backend`` names a plugin of the entry-point group ``bt_companion.reasoners``
(:mod:`bt_companion.reasoning.backends`): the backend declares its options, defaults and
ranges, and this module checks a profile against that declaration without knowing any
backend. Besides the backend's own options, every profile may set how the worker treats it:
``deadline_s`` (abandon a request after this), ``max_age_s`` (use an answer while it is at
most this old; unset, each question keeps its own limit: 30 s for the group, 10 s for the
cell), ``period_s`` (how often the skills re-ask) and ``latency`` (a latency model
in sim time, for the sim only)::

    latency: 1.12                                    # fixed seconds
    latency: {fixed_s: 1.12}
    latency: {dist: lognormal, mean_s: 1.12, std_s: 0.3}
    latency: {dist: normal, mean_s: 1.12, std_s: 0.3, min_s: 0.2}
    latency: {dist: uniform, low_s: 0.8, high_s: 1.6}
    latency: {paper: gemini-2.5-flash-lite}          # the paper's mean, lognormal with cv 0.25

The paper reports only mean latencies; the coefficient of variation 0.25 of the ``paper``
presets is our assumption (network VLM latencies are right-skewed, hence lognormal).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bt_companion.errors import ConfigError
from bt_companion.reasoning.backends import WORKER_KEYS, get_backend

log = logging.getLogger(__name__)

#: The backend of the default ``offline`` profile, and of every profile's fallback (docs/ARCHITECTURE.md).
FALLBACK_BACKEND = "geometric"
DEFAULT_PROFILE = "offline"

# Mean VLM latencies of the paper (s): 30 scenes, 5-10 people.
PAPER_LATENCY_S = {
    "gemini-2.5-flash": 2.97,
    "gpt-4.1": 3.89,
    "gemini-2.5-flash-lite": 1.12,
    "gpt-4.1-mini": 1.35,
    "qwen2.5-vl-7b": 0.7,
}
PAPER_LATENCY_CV = 0.25
#: The paper's VLM latency against group size (members, mean s): 1.07 s at 3, 1.67 s at 7, 2.77 s at 12.
PAPER_GROUP_SIZE_LATENCY_S = ((3, 1.07), (7, 1.67), (12, 2.77))
#: Seconds a latency model, a deadline, an answer's age or a re-ask period may be at most: more
#: is a typo (an hour per VLM answer), and unbounded values overflow (3 x 1e308 is inf).
MAX_SECONDS = 3600.0
#: A profile's ``seed`` seeds numpy's generator: a non-negative integer below 2**63.
MAX_SEED = 2**63 - 1

# The profile keys of the worker; every other key is one of the backend's declared options.
_WORKER_KEYS = WORKER_KEYS

_logged_defaults: set[str] = set()


@dataclass(frozen=True)
class LatencyModel:
    """A latency in sim time per request: fixed, or drawn from a distribution."""

    dist: str = "fixed"
    mean_s: float = 0.0
    std_s: float = 0.0
    low_s: float = 0.0
    high_s: float = 0.0
    min_s: float = 0.0

    def sample(self, rng: np.random.Generator) -> float:
        if self.dist == "fixed":
            value = self.mean_s
        elif self.dist == "normal":
            value = rng.normal(self.mean_s, self.std_s)
        elif self.dist == "lognormal":
            # Parameters of the underlying normal that give this mean and std.
            sigma2 = math.log(1.0 + (self.std_s / self.mean_s) ** 2)
            value = rng.lognormal(math.log(self.mean_s) - sigma2 / 2.0, math.sqrt(sigma2))
        elif self.dist == "uniform":
            value = rng.uniform(self.low_s, self.high_s)
        else:  # guarded by from_config
            raise ValueError(f"unknown latency distribution {self.dist!r}")
        return max(self.min_s, float(value))

    @property
    def mean(self) -> float:
        """The model's mean (ignoring the ``min_s`` floor), for defaults and reports."""
        return (self.low_s + self.high_s) / 2.0 if self.dist == "uniform" else self.mean_s

    @classmethod
    def from_config(cls, value: Any, where: str) -> LatencyModel:
        """Build from a profile's ``latency:`` value; ConfigError names ``where``."""

        def num(key: str, v: Any, positive: bool = False) -> float:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or (isinstance(v, int) and abs(v) > MAX_SECONDS) \
                    or not math.isfinite(v) or not 0 <= v <= MAX_SECONDS:
                raise ConfigError(f"{where}: latency {key} must be a number of seconds in 0..{MAX_SECONDS:g}, "
                                  f"got {_number(v)}")
            if positive and v <= 0:
                raise ConfigError(f"{where}: latency {key} must be > 0, got {v!r}")
            return float(v)

        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return cls(dist="fixed", mean_s=num("seconds", value))
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: latency must be seconds or a mapping, got {type(value).__name__}")
        value = dict(value)
        if not all(isinstance(k, str) for k in value):
            raise ConfigError(f"{where}: latency keys must be strings, got {sorted(map(str, value))}")
        if "paper" in value:
            if set(value) != {"paper"}:
                raise ConfigError(f"{where}: latency 'paper' takes no other keys, got {sorted(value)}")
            model = value["paper"].lower() if isinstance(value["paper"], str) else None
            if model not in PAPER_LATENCY_S:
                known = sorted(PAPER_LATENCY_S)
                shown = repr(model) if model is not None and len(model) <= 40 else f"a {type(value['paper']).__name__}"
                raise ConfigError(f"{where}: latency paper model must be one of {known}, got {shown}")
            mean = PAPER_LATENCY_S[model]
            return cls(dist="lognormal", mean_s=mean, std_s=PAPER_LATENCY_CV * mean)
        if "fixed_s" in value:
            if set(value) != {"fixed_s"}:
                raise ConfigError(f"{where}: latency 'fixed_s' takes no other keys, got {sorted(value)}")
            return cls(dist="fixed", mean_s=num("fixed_s", value["fixed_s"]))
        dist = value.get("dist")
        allowed = {
            "normal": {"dist", "mean_s", "std_s", "min_s"},
            "lognormal": {"dist", "mean_s", "std_s", "min_s"},
            "uniform": {"dist", "low_s", "high_s", "min_s"},
        }
        if not isinstance(dist, str) or dist not in allowed:
            raise ConfigError(
                f"{where}: latency needs fixed_s, paper, or dist one of {sorted(allowed)}; got keys {sorted(value)}"
            )
        unknown = set(value) - allowed[dist]
        if unknown:
            raise ConfigError(f"{where}: latency {dist} does not take {sorted(unknown)}")
        need = allowed[dist] - {"dist", "min_s"}
        missing = need - set(value)
        if missing:
            raise ConfigError(f"{where}: latency {dist} needs {sorted(missing)}")
        min_s = num("min_s", value.get("min_s", 0.0))
        if dist == "uniform":
            low, high = num("low_s", value["low_s"]), num("high_s", value["high_s"])
            if high < low:
                raise ConfigError(f"{where}: latency uniform needs low_s <= high_s, got {low} > {high}")
            return cls(dist="uniform", low_s=low, high_s=high, min_s=min_s)
        mean = num("mean_s", value["mean_s"], positive=dist == "lognormal")
        std = num("std_s", value["std_s"])
        if dist == "lognormal" and std > 100.0 * mean:
            # sample() takes log(1 + (std/mean)^2): a tiny mean with a large std overflows it.
            raise ConfigError(f"{where}: latency lognormal needs std_s <= 100 * mean_s, got {std:g} and {mean:g}")
        return cls(dist=dist, mean_s=mean, std_s=std, min_s=min_s)


@dataclass(frozen=True)
class GroupSizeLatency:
    """A latency that grows with the size of the group asked about (the paper's group-size study).

    The mean is interpolated linearly through the paper's points (:data:`PAPER_GROUP_SIZE_LATENCY_S`;
    5 members: 1.37 s, 9: 2.11 s) and held flat beyond them; each draw is lognormal with the
    presets' coefficient of variation. The size is that of the group the request names (the
    cell question's group, the group question's group in force), or the number of tracks in the
    scene when there is none yet: more people in the picture, more tokens to read and write.
    """

    points: tuple[tuple[int, float], ...] = PAPER_GROUP_SIZE_LATENCY_S
    cv: float = PAPER_LATENCY_CV

    def mean_for(self, n_people: int) -> float:
        sizes, means = zip(*self.points, strict=True)
        return float(np.interp(n_people, sizes, means))

    @staticmethod
    def size_of(request: tuple[Any, ...]) -> int:
        group = request[1] if len(request) > 1 else None
        members = getattr(group, "members", None)
        if members:
            return len(members)
        scene = request[0] if request else None
        return len(getattr(scene, "tracks", ()))

    def sample_for(self, request: tuple[Any, ...], rng: np.random.Generator) -> float:
        mean = self.mean_for(self.size_of(request))
        return LatencyModel(dist="lognormal", mean_s=mean, std_s=self.cv * mean).sample(rng)

    def sample(self, rng: np.random.Generator) -> float:
        """Without a request: the largest group's latency (the cautious choice)."""
        return LatencyModel(dist="lognormal", mean_s=self.mean, std_s=self.cv * self.mean).sample(rng)

    @property
    def mean(self) -> float:
        """The largest mean: what the default deadline must leave room for."""
        return max(m for _, m in self.points)


@dataclass(frozen=True)
class ReasonerProfile:
    """A resolved profile: which backend with which options, and how the worker treats it."""

    name: str
    backend: str
    options: dict[str, Any] = field(default_factory=dict)
    latency: Any = None  # a LatencyModel, or a backend's own LatencySampler (a preset's), or None
    deadline_s: float = 6.0
    max_age_s: float | None = None  # None: each question's own limit (reasoning/asking.py)
    period_s: float = 1.0
    seed: int = 0
    resolved_from: str | None = None

    @property
    def inline(self) -> bool:
        """Whether the backend answers on the tick's thread (fast, deterministic: the geometric one)."""
        return get_backend(self.backend, f"config reasoners.{self.name}").inline


def _number(v: Any) -> str:
    """A value for a message: a number as it is (a huge integer by its size), anything else by its type."""
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) >= 2**63:
        return "an integer out of range"
    return repr(v) if v is None or isinstance(v, (bool, int, float)) else f"a {type(v).__name__}"


def _positive(profile: Mapping[str, Any], key: str, default: float, where: str) -> float:
    v = profile.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or (isinstance(v, int) and abs(v) > MAX_SECONDS) \
            or not math.isfinite(v) or not 0 < v <= MAX_SECONDS:
        raise ConfigError(f"{where}: {key} must be a number of seconds > 0 and <= {MAX_SECONDS:g}, got {_number(v)}")
    return float(v)


def default_notice_given() -> None:
    """Say no more that ``vlm`` resolves to the geometric reasoner: the caller has told the user.

    A bench states it once in its header; without this, each of its episode processes
    would log the same line again.
    """
    _logged_defaults.add("vlm")


def resolve_profile(config: Mapping[str, Any] | None, name: str) -> ReasonerProfile:
    """The profile ``name`` from ``config["reasoners"]``; ConfigError says what is wrong and where.

    Without a ``reasoners`` section, ``vlm`` and ``offline`` (and ``geometric``) resolve to
    the geometric reasoner; ``vlm`` says so in the log once per process.
    """
    reasoners = (config or {}).get("reasoners")
    if not reasoners:
        if name in ("vlm", "offline", "geometric"):
            if name == "vlm" and name not in _logged_defaults:
                _logged_defaults.add(name)
                log.warning("no 'reasoners' in the run config: reasoner 'vlm' resolves to 'offline' (geometric)")
            spec = get_backend(FALLBACK_BACKEND, f"reasoner profile '{name}'")
            defaults = spec.options({}, f"reasoner profile '{name}'")
            return ReasonerProfile(
                name=name, backend=FALLBACK_BACKEND, deadline_s=spec.default_deadline_s(defaults),
                period_s=spec.default_period_s(defaults),
                resolved_from=None if name != "vlm" else "offline (no reasoners config)",
            )
        raise ConfigError(f"reasoner profile '{name}' is not defined: the run config has no 'reasoners' section")
    if not isinstance(reasoners, Mapping):
        raise ConfigError(f"config 'reasoners' must be a mapping of profile names, got {type(reasoners).__name__}")
    if name not in reasoners:
        raise ConfigError(
            f"reasoner profile '{name}' is not defined in config 'reasoners' (defined: {sorted(reasoners)})"
        )
    profile = reasoners[name]
    where = f"config reasoners.{name}"
    if not isinstance(profile, Mapping):
        # The type, not the value: a key pasted here by mistake must not reach a log.
        raise ConfigError(f"{where}: must be a mapping, got {type(profile).__name__}")
    backend = profile.get("backend")
    spec = get_backend(backend, where)
    given = {k: v for k, v in profile.items() if k not in _WORKER_KEYS}
    options = spec.checked_values(given, where, also_allowed=_WORKER_KEYS)
    declared = spec.options(options, where)
    latency = LatencyModel.from_config(profile["latency"], where) if "latency" in profile \
        else spec.default_latency(declared)
    default_deadline = spec.default_deadline_s(declared)
    if latency is not None:
        # Leave room above the modelled mean, or every modelled answer would be "late".
        default_deadline = min(MAX_SECONDS, max(default_deadline, 3.0 * latency.mean + 0.5))
    seed = profile.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed <= MAX_SEED:
        # numpy's generator takes no negative seed: -1 would fail when the worker is made, not here
        raise ConfigError(f"{where}: seed must be an integer in 0..2**63-1, got {_number(seed)}")
    return ReasonerProfile(
        name=name,
        backend=spec.name,
        options=options,
        latency=latency,
        deadline_s=_positive(profile, "deadline_s", default_deadline, where),
        max_age_s=_positive(profile, "max_age_s", 0.0, where) if "max_age_s" in profile else None,
        period_s=_positive(profile, "period_s", spec.default_period_s(declared), where),
        seed=seed,
    )


def build_reasoner(profile: ReasonerProfile, truth: Any = None) -> Any:
    """Construct the profile's reasoner (a Reasoner); backends' SDKs are imported only here.

    The options are checked against the backend's declaration again, so a profile made in
    code (not by :func:`resolve_profile`) is held to the same rules. A backend that answers
    from the simulator's ground truth gets ``truth`` (``Context.truth``), and is refused without it.
    """
    where = f"config reasoners.{profile.name}"
    spec = get_backend(profile.backend, where)
    options = spec.options(profile.options, where, also_allowed=_WORKER_KEYS)
    try:
        if spec.needs_truth:
            if truth is None:
                raise ConfigError(f"{where}: backend '{spec.name}' answers from the simulator's ground truth, so it "
                                  "runs only in the sim (bt-companion sim / bench); on a robot use a real backend")
            return spec.build_with_truth(options, profile, truth)
        return spec.build(options, profile)
    except ConfigError as exc:  # a backend's own check (a missing key, a bad URL): say which profile
        message = str(exc)
        if message.startswith(where):
            raise
        raise ConfigError(f"{where}: {message}") from None


def fallback_profile() -> ReasonerProfile:
    """The profile of every service's fallback: the geometric reasoner with its defaults."""
    return ReasonerProfile(name="fallback", backend=FALLBACK_BACKEND)
