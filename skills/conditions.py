"""Generic conditions on blackboard data: present, fresh, or wait until fresh.

Freshness is judged on the run's clock (sim time, ROS time or a manual clock), never
the wall clock. A value's age comes from its own stamp (``stamp_field``, ``t`` by
default, which every bt_companion message carries); a value without one is aged from
the tick at which the condition first saw it change, which is the best a consumer can
know about a stamp-less value.
"""

from __future__ import annotations

import math
from typing import Any

from py_trees.common import Status
from py_trees.ports import PortInformation

from bt_companion.tree.skill import Param, Skill


class BlackboardCondition(Skill):
    """Succeed when the input has data (and, with max_age_s, is no older than that); else fail."""

    INPUT_PORTS = {
        "value": PortInformation(data_type=object, required=False, description="the data to check"),
    }
    OUTPUT_PORTS: dict[str, PortInformation] = {}
    PARAMETERS = {
        "max_age_s": Param(float, default=None, nullable=True, minimum=0.0,
                           description="maximum age in seconds on the run clock; null: presence only"),
        "stamp_field": Param(str, default="t", description="attribute holding the value's time stamp"),
    }

    def __init__(self, name: str | None = None, **params: Any) -> None:
        super().__init__(name=name, **params)
        self._last_seen: Any = None
        self._first_seen_t = -math.inf

    def age_s(self) -> float | None:
        """Age of the input on the run clock, or None when there is no data."""
        value = self.read_input("value")
        if value is None:
            return None
        now = self.clock.now()
        stamp = getattr(value, self.params.stamp_field, None)
        if isinstance(stamp, (int, float)) and not isinstance(stamp, bool) and math.isfinite(stamp):
            return now - float(stamp)
        if value is not self._last_seen:
            self._last_seen = value
            self._first_seen_t = now
        return now - self._first_seen_t

    def is_satisfied(self) -> bool:
        age = self.age_s()
        if age is None:
            self.feedback_message = "no data"
            return False
        limit = self.params.max_age_s
        if limit is not None and age > limit:
            self.feedback_message = f"stale: {age:.2f} s old > {limit:.2f} s"
            return False
        self.feedback_message = f"fresh: {age:.2f} s old"
        return True

    def update(self) -> Status:
        return Status.SUCCESS if self.is_satisfied() else Status.FAILURE


class FreshData(BlackboardCondition):
    """Succeed when the input is no older than max_age_s on the run clock; else fail."""

    PARAMETERS = {
        **BlackboardCondition.PARAMETERS,
        "max_age_s": Param(float, minimum=0.0, description="maximum age in seconds on the run clock"),
    }


class WaitForFreshData(FreshData):
    """Keep RUNNING until the input is fresh, then succeed; fail after timeout_s of waiting."""

    PARAMETERS = {
        **FreshData.PARAMETERS,
        "timeout_s": Param(float, default=None, nullable=True, minimum=0.0,
                           description="give up (FAILURE) after this long; null: wait forever"),
    }

    def initialise(self) -> None:
        self._started_t = self.clock.now()

    def update(self) -> Status:
        if self.is_satisfied():
            return Status.SUCCESS
        timeout = self.params.timeout_s
        if timeout is not None and self.clock.now() - self._started_t > timeout:
            self.feedback_message = f"timed out after {timeout:.2f} s: {self.feedback_message}"
            return Status.FAILURE
        return Status.RUNNING


__all__ = ["BlackboardCondition", "FreshData", "WaitForFreshData"]
