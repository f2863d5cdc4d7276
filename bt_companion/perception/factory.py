"""Build a detector by name, so trees, CLIs and configs pick one with a string."""

from __future__ import annotations

from typing import Any

from bt_companion.errors import ConfigError
from bt_companion.perception.detect import ClassicalDetector, DetectorConfig
from bt_companion.perception.types import Detector

DETECTORS = ("classical", "learned")


def make_detector(kind: str = "classical", weights: str | None = None, **params: Any) -> Detector:
    """Return the detector ``kind``: ``classical`` (default) or ``learned`` (needs ``weights``).

    ``params`` go to the classical detector's DetectorConfig (the learned detector uses
    them for its obstacle layer and crop). Bad names and values raise ConfigError, which the
    CLI prints in one line.
    """
    try:
        config = DetectorConfig.from_dict(params)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"detector: {exc}") from exc
    if kind == "classical":
        if weights:
            raise ConfigError("detector 'classical' takes no weights; use detector 'learned' for weights")
        return ClassicalDetector(config)
    if kind == "learned":
        if not weights:
            raise ConfigError("detector 'learned' needs a weights path (a checkpoint from save_checkpoint)")
        from bt_companion.perception.learned import LearnedDetector  # torch is only needed here

        return LearnedDetector.from_checkpoint(weights, obstacle_config=config)
    raise ConfigError(f"unknown detector {kind!r}; choose one of {list(DETECTORS)}")


__all__ = ["DETECTORS", "make_detector"]
