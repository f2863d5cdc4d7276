"""``bt-companion sim --watch``: the tree's status, redrawn in the terminal as it runs.

Why: py_trees_ros' tree watcher and Groot show which branch runs and why a node failed while
the robot moves; this is the same for a run with no ROS at all. A post-tick hook on the
:class:`~bt_companion.tree.runtime.Runtime` draws the snapshot of ``tree/snapshot.py`` (the
tree with status marks and feedback, then the blackboard keys the tree uses) at most once a
``period_s`` of the *run's* clock, so in the sim it follows sim time however fast the sim runs.

On a terminal each drawing replaces the last (ANSI clear screen and home); into a file or a
pipe the drawings follow one another, separated by a line, so a log stays readable. A stream
that fails (a closed pipe) ends the watch quietly: watching must never stop the robot.
"""

from __future__ import annotations

import logging
import math
from typing import Any, TextIO

from bt_companion.tree.snapshot import render_text, runtime_snapshot

log = logging.getLogger(__name__)

CLEAR = "\x1b[H\x1b[2J"  # cursor home, clear the screen
SEPARATOR = "-" * 72


class TerminalWatch:
    """Post-tick hook: ``runtime.post_tick.append(TerminalWatch(sys.stderr))``; see the module docstring."""

    def __init__(self, stream: TextIO, period_s: float = 1.0, *, blackboard: bool = True,
                 width: int = 160) -> None:
        if not (math.isfinite(period_s) and period_s >= 0):
            raise ValueError(f"period_s must be a finite number >= 0, got {period_s}")
        self.stream = stream
        self.period_s = float(period_s)
        self.blackboard = blackboard
        self.width = width
        self.tty = _isatty(stream)
        encoding = str(getattr(stream, "encoding", "") or "").lower().replace("-", "")
        self.unicode = encoding.startswith("utf")
        self.drawn = 0  # how many times it drew (for tests and the curious)
        self._last: float | None = None
        self._dead = False

    def __call__(self, runtime: Any) -> None:
        if self._dead:
            return
        now = float(runtime.context.clock.now())
        if self._last is not None and now >= self._last and now - self._last < self.period_s - 1e-9:
            return
        self._last = now
        self.draw(render_text(runtime_snapshot(runtime), unicode=self.unicode, blackboard=self.blackboard,
                              width=self.width))

    def draw(self, text: str) -> None:
        """Write one drawing: replacing the screen on a terminal, appended with a separator elsewhere."""
        try:
            if self.tty:
                self.stream.write(CLEAR + text + "\n")
            else:
                self.stream.write(text + "\n" + SEPARATOR + "\n")
            self.stream.flush()
        except (OSError, ValueError) as exc:  # a closed pipe or file: stop watching, keep running
            self._dead = True
            log.warning("tree watch stopped: cannot write to its stream (%s)", exc)
            return
        self.drawn += 1


def _isatty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, OSError, ValueError):
        return False


__all__ = ["CLEAR", "SEPARATOR", "TerminalWatch"]
