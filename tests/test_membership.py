"""Membership changes confirmed after confirm_s, timed when first seen, each bumping requery."""

from __future__ import annotations

import pytest

from bt_companion.reasoning.membership import MembershipConfig, MembershipMonitor

ABC, AB, ABD = frozenset({1, 2, 3}), frozenset({1, 2}), frozenset({1, 2, 4})


def test_a_leave_is_reported_after_confirm_s_with_the_time_it_was_first_seen() -> None:
    m = MembershipMonitor(MembershipConfig(confirm_s=0.5))
    assert m.update(ABC, 0.0) == ()
    assert m.update(AB, 1.0) == () and m.update(AB, 1.4) == ()
    (change,) = m.update(AB, 1.5)
    assert (change.kind, change.ids, change.t) == ("left", frozenset({3}), 1.0)
    assert m.requery == 1 and m.confirmed == AB


def test_a_flicker_shorter_than_confirm_s_is_no_change() -> None:
    m = MembershipMonitor(MembershipConfig(confirm_s=0.5))
    m.update(ABC, 0.0)
    m.update(AB, 1.0)
    m.update(ABC, 1.3)  # back before it was confirmed
    assert m.update(ABC, 2.0) == () and m.events == [] and m.requery == 0


def test_a_swap_is_one_leave_and_one_join_and_one_requery() -> None:
    m = MembershipMonitor(MembershipConfig(confirm_s=0.0))
    m.update(ABC, 0.0)
    changes = m.update(ABD, 0.1)
    assert {(c.kind, c.ids) for c in changes} == {("left", frozenset({3})), ("joined", frozenset({4}))}
    assert m.requery == 1


def test_a_changing_candidate_restarts_the_wait() -> None:
    m = MembershipMonitor(MembershipConfig(confirm_s=0.5))
    m.update(ABC, 0.0)
    m.update(AB, 1.0)
    m.update(ABD, 1.3)  # another candidate: the clock starts again
    assert m.update(ABD, 1.7) == ()
    (left, joined) = m.update(ABD, 1.8)
    assert left.t == joined.t == 1.3


def test_confirm_s_range() -> None:
    with pytest.raises(ValueError, match=r"MembershipConfig\.confirm_s must be >= 0"):
        MembershipConfig(confirm_s=-1.0)
