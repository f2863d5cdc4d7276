"""Members who veer off leave the companion group while still near; formation changes do not.

Hand-made scenes of three people walking +x at 1.1 m/s abreast (y = 0.8, 0, -0.8), the robot
beside them at y = -2. Each scene is built at time ``t`` with 4 s of history sampled at 10 Hz,
as the tracker gives it.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from bt_companion.model import Group, RobotState, Scene, Track
from bt_companion.reasoning.geometric import CompanionParams, GeometricReasoner, veering_apart

SPEED = 1.1
TURN = 10.0  # when the change starts
ALL = Group(frozenset({1, 2, 3}), TURN - 1.0)

Path = Callable[[float], tuple[float, float]]


def track(track_id: int, fn: Path, t: float, history_s: float = 4.0) -> Track:
    ts = np.arange(t - history_s, t + 1e-9, 0.1)
    xy = np.array([fn(s) for s in ts])
    v = (np.array(fn(t)) - np.array(fn(t - 0.1))) / 0.1
    return Track(id=track_id, t=t, x=float(xy[-1, 0]), y=float(xy[-1, 1]), vx=float(v[0]), vy=float(v[1]),
                 history=np.column_stack([ts, xy]))


def straight(y: float) -> Path:
    return lambda s: (SPEED * s, y)


def veering(y: float, angle_deg: float) -> Path:
    """Walks with the group, then from TURN on at ``angle_deg`` to the right of the heading."""
    a = math.radians(angle_deg)

    def fn(s: float) -> tuple[float, float]:
        if s < TURN:
            return (SPEED * s, y)
        d = s - TURN
        return (SPEED * TURN + SPEED * math.cos(a) * d, y - SPEED * math.sin(a) * d)

    return fn


def scene(t: float, third: Path) -> Scene:
    tracks = (track(1, straight(0.0), t), track(2, straight(0.8), t), track(3, third, t))
    robot = RobotState(t=t, x=SPEED * t - 0.5, y=-2.0, yaw=0.0, vx=SPEED)
    return Scene(t=t, robot=robot, tracks=tracks)


def members_at(t: float, third: Path, reasoner: GeometricReasoner | None = None) -> frozenset[int]:
    ans = (reasoner or GeometricReasoner()).identify_group(scene(t, third), ALL)
    assert ans.ok
    return ans.group.members


def first_drop(third: Path, reasoner: GeometricReasoner | None = None, until: float = 4.0) -> float | None:
    """Seconds after TURN until member 3 is first left out (scenes every 0.1 s), or None."""
    for k in range(int(until * 10) + 1):
        t = TURN + 0.1 * k
        if 3 not in members_at(t, third, reasoner):
            return round(0.1 * k, 1)
    return None


def gap_to_group(t: float, third: Path) -> float:
    x, y = third(t)
    return min(math.hypot(x - SPEED * t, y - yy) for yy in (0.0, 0.8))


@pytest.mark.parametrize("angle", [45.0, 30.0, 90.0])
def test_a_member_veering_off_leaves_within_about_a_second_while_still_near(angle: float) -> None:
    leaver = veering(-0.8, angle)
    dropped = first_drop(leaver)
    assert dropped is not None and 0.5 <= dropped <= 1.3, dropped
    # ... while still closer than leave_distance_m to a member: the old rule alone keeps it
    assert gap_to_group(TURN + dropped, leaver) < CompanionParams().leave_distance_m
    old = GeometricReasoner(veer_window_s=0.0)
    assert 3 in members_at(TURN + dropped, leaver, old)
    # once gone, it stays gone
    assert all(3 not in members_at(TURN + dropped + dt, leaver) for dt in (0.3, 0.8, 1.5))
    assert "left [3]" in GeometricReasoner().identify_group(scene(TURN + dropped, leaver), ALL).reasoning


def test_a_member_going_ahead_in_a_formation_change_is_kept() -> None:
    # the outer member speeds up to 1.6 m/s for a second (0.5 m ahead), then walks on
    def ahead(s: float) -> tuple[float, float]:
        extra = 0.5 * min(max(s - TURN, 0.0), 1.0)
        return (SPEED * s + extra, -0.8)

    assert first_drop(ahead) is None


def test_members_closing_into_single_file_are_kept() -> None:
    # the outer member steps in behind member 1 (0.8 m sideways, 0.6 m back, over 2 s)
    def file_in(s: float) -> tuple[float, float]:
        f = min(max(s - TURN, 0.0), 2.0) / 2.0
        return (SPEED * s - 0.6 * f, -0.8 + 0.8 * f)

    assert first_drop(file_in) is None


def test_a_member_who_stops_for_a_moment_is_kept() -> None:
    # stops for 1.2 s (tying a shoe) while the others walk on: 1.3 m behind, then follows
    def stop(s: float) -> tuple[float, float]:
        return (SPEED * (s - min(max(s - TURN, 0.0), 1.2)), -0.8)

    assert first_drop(stop, until=1.2) is None


def test_a_sidestep_towards_the_group_is_not_veering_apart() -> None:
    # the outer member steps 0.4 m in towards member 1 at 0.6 m/s: sideways, but closing in
    def step_in(s: float) -> tuple[float, float]:
        return (SPEED * s, -0.8 + 0.6 * min(max(s - TURN, 0.0), 0.66))

    t = TURN + 1.0
    sc = scene(t, step_in)
    apart = veering_apart(sc, [0, 1, 2], GeometricReasoner().partition_params, CompanionParams())
    assert not apart.any()
    apart = veering_apart(scene(t, veering(-0.8, 45.0)), [0, 1, 2], GeometricReasoner().partition_params,
                          CompanionParams())
    assert apart[2, 0] and apart[2, 1] and not apart[0, 1]


def test_without_history_nobody_is_veering() -> None:
    sc = scene(TURN + 1.0, veering(-0.8, 45.0))
    bare = tuple(Track(id=tr.id, t=tr.t, x=tr.x, y=tr.y, vx=tr.vx, vy=tr.vy) for tr in sc.tracks)
    sc = Scene(t=sc.t, robot=sc.robot, tracks=bare)
    assert not veering_apart(sc, [0, 1, 2], GeometricReasoner().partition_params, CompanionParams()).any()


def test_a_member_stepping_round_a_passer_by_is_kept() -> None:
    # the outer member sidesteps 0.6 m outwards in a second for someone walking through
    # the group, then walks on: sideways and apart, but round a stranger, not away
    def dodge(s: float) -> tuple[float, float]:
        return (SPEED * s, -0.8 - 0.6 * min(max(s - TURN, 0.0), 1.0))

    def crosser(s: float) -> tuple[float, float]:  # crosses the group's path at 1 m/s
        return (SPEED * TURN + 0.6, 1.5 - 1.0 * (s - TURN + 1.0))

    for k in range(13):
        t = TURN + 0.1 * k
        sc = scene(t, dodge)
        sc = Scene(t=t, robot=sc.robot, tracks=(*sc.tracks, track(9, crosser, t)))
        ans = GeometricReasoner().identify_group(sc, ALL)
        assert ans.group.members == frozenset({1, 2, 3}), t
    # without the stranger the same sidestep reads as walking off (a known limit: a sidestep
    # with no visible cause drops the member until it re-joins after join_overlap_s)
    assert first_drop(dodge, until=1.2) is not None
