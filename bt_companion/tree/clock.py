"""The clocks, re-exported for tree code; they live in the core (``bt_companion.clock``)
so that reasoning and control can use them without importing py_trees."""

from bt_companion.clock import Clock, ManualClock, WallClock

__all__ = ["Clock", "ManualClock", "WallClock"]
