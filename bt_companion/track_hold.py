"""Tracks whose estimate broke (a NaN, an infinity) held on their last good one, not dropped.

It sits at the base of the package, beside ``model``, because two layers that must not import
each other use it: perception's oracle path (DetectPeople) and the command gate.
"""

from __future__ import annotations

import math

from bt_companion.model import Track

#: How long a track whose estimate turned non-finite is held (predicted on from its last finite
#: estimate) while its ID keeps being reported: a NaN is a broken estimate of someone who is
#: still there, not an empty place, and the tracker itself vouches for the ID; past this long
#: a straight-line guess is worth less than no guess.
NAN_HOLD_S = 3.0


class FiniteTrackHold:
    """Tracks with every value finite, a broken one replaced by its last finite estimate, predicted.

    Why not drop it: dropping a NaN track hides a person the tracker still
    reports, and the controller and the gate then drive into where they walk. Held tracks
    keep their ID, history and velocity, are moved on at their last velocity, and their
    confidence falls with the hold's age; an ID that stops being reported, or is broken for
    longer than ``hold_s``, is let go. DetectPeople and the command gate each keep their own instance.
    """

    def __init__(self, hold_s: float = NAN_HOLD_S) -> None:
        self.hold_s = hold_s
        self._last: dict[int, Track] = {}
        self.held = 0  # tracks held in the last call

    def __call__(self, tracks: tuple[Track, ...] | list[Track], t: float) -> tuple[Track, ...]:
        """The tracks of one frame at time ``t`` (the frame's clock, for a track whose own stamp broke)."""
        out: list[Track] = []
        last: dict[int, Track] = {}
        self.held = 0
        for tr in tracks:
            if all(math.isfinite(float(v)) for v in (tr.t, tr.x, tr.y, tr.vx, tr.vy)):
                out.append(tr)
                last[tr.id] = tr
                continue
            good = self._last.get(tr.id)
            if good is None or not math.isfinite(t) or t - good.t > self.hold_s:
                continue
            dt = max(0.0, t - good.t)
            out.append(Track(id=good.id, t=t, x=good.x + good.vx * dt, y=good.y + good.vy * dt, vx=good.vx,
                             vy=good.vy, history=good.history,
                             confidence=good.confidence * max(0.05, 1.0 - dt / self.hold_s)))
            last[tr.id] = good  # the hold counts from the last finite estimate
            self.held += 1
        self._last = last
        return tuple(out)
