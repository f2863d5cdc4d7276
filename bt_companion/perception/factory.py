"""Build a detector by name, so trees, CLIs and configs pick one with a string."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from bt_companion.errors import ConfigError
from bt_companion.perception.detect import ClassicalDetector, DetectorConfig
from bt_companion.perception.types import Detector

DETECTORS = ("classical", "learned")
#: The shipped weights of the learned detector (trained by benchmarks/train_detector.py).
WEIGHTS_FILE = "pointnet_people.pt"


def default_weights_path() -> Path:
    """The learned detector's shipped checkpoint, beside this module (``weights/``)."""
    return Path(__file__).resolve().parent / "weights" / WEIGHTS_FILE


def make_detector(kind: str = "classical", weights: str | Path | None = None, **params: Any) -> Detector:
    """Return the detector ``kind``: ``classical`` (default) or ``learned``.

    ``learned`` loads ``weights`` when given, else the shipped ``default_weights_path()``.
    ``params`` go to the classical detector's DetectorConfig (the learned detector's
    proposals and obstacle layer use it too). Bad names and values, and a missing or
    unreadable checkpoint, raise ConfigError, which the CLI prints in one line.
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
        from bt_companion.perception.learned import LearnedDetector  # torch is only needed here

        return LearnedDetector.from_checkpoint(weights or default_weights_path(), detector_config=config)
    raise ConfigError(f"unknown detector {kind!r}; choose one of {list(DETECTORS)}")


__all__ = ["DETECTORS", "WEIGHTS_FILE", "default_weights_path", "make_detector"]
