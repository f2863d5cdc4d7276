"""The geometric reasoner's companion group: seeded by the robot, kept with hysteresis."""

from __future__ import annotations

import numpy as np
import pytest
from reasoning_helpers import walking_track

from bt_companion.errors import ConfigError
from bt_companion.model import Group, RobotState, Scene, Track
from bt_companion.reasoning.base import Reasoner
from bt_companion.reasoning.geometric import GeometricReasoner
from bt_companion.reasoning.profiles import build_reasoner, resolve_profile

T = 10.0


def path_track(track_id: int, fn, t: float = T, history_s: float = 4.0) -> Track:
    """A track whose position at time s is fn(s) -> (x, y); velocity by finite difference."""
    ts = np.arange(t - history_s, t + 1e-9, 0.2)
    xy = np.array([fn(s) for s in ts])
    v = (np.array(fn(t)) - np.array(fn(t - 0.2))) / 0.2
    return Track(id=track_id, t=t, x=float(xy[-1, 0]), y=float(xy[-1, 1]), vx=float(v[0]), vy=float(v[1]),
                 history=np.column_stack([ts, xy]))


def robot(vx: float = 1.1, x: float = 11.0, y: float = -1.2) -> RobotState:
    return RobotState(t=T, x=x, y=y, yaw=0.0, vx=vx)


def walking_group(*extra: Track, rb: RobotState | None = None) -> Scene:
    members = (walking_track(1, 11.0, 0.0, 1.1, 0.0), walking_track(2, 11.2, 0.8, 1.1, 0.0),
               walking_track(3, 10.6, 0.4, 1.1, 0.0))
    return Scene(t=T, robot=rb or robot(), tracks=members + extra)


def test_is_a_reasoner():
    r = GeometricReasoner()
    assert isinstance(r, Reasoner) and r.name == "geometric"


def test_seeded_by_who_walks_with_the_robot():
    passer = walking_track(9, 13.0, 2.5, -1.2, 0.0)  # oncoming, close right now
    bystander = walking_track(12, 12.0, -3.0, 0.0, 0.0)  # standing 2 m from the robot
    ans = GeometricReasoner().identify_group(walking_group(passer, bystander), None)
    assert ans.ok and ans.group.members == frozenset({1, 2, 3})
    assert ans.backend == "geometric" and ans.t == T and ans.latency_s >= 0.0
    assert "seeded" in ans.reasoning


def test_standing_start_seeds_the_people_near_the_robot():
    tracks = (walking_track(1, 1.0, 0.0, 0.0, 0.0), walking_track(2, 1.0, 0.8, 0.0, 0.0),
              walking_track(7, 9.0, 5.0, 0.0, 0.0))
    scene = Scene(t=T, robot=RobotState(t=T, x=0.0, y=-1.2, yaw=0.0), tracks=tracks)
    ans = GeometricReasoner().identify_group(scene, None)
    assert ans.group.members == frozenset({1, 2})


def test_nobody_near_is_an_error_answer():
    scene = Scene(t=T, robot=robot(x=-20.0), tracks=walking_group().tracks)
    ans = GeometricReasoner().identify_group(scene, None)
    assert not ans.ok and ans.group is None and "nobody" in ans.error
    empty = GeometricReasoner().identify_group(Scene(t=T, robot=robot(), tracks=()), None)
    assert not empty.ok


def test_member_who_walks_off_leaves():
    turn = T - 2.5  # member 3 turned left 2.5 s ago and walks away at 1.4 m/s

    def leaver(s):
        if s < turn:
            return (1.1 * (s - T) + 10.6, 0.4)
        return (1.1 * (turn - T) + 10.6 + 0.3 * (s - turn), 0.4 + 1.35 * (s - turn))

    scene = Scene(t=T, robot=robot(), tracks=(*walking_group().tracks[:2], path_track(3, leaver)))
    ans = GeometricReasoner().identify_group(scene, Group(frozenset({1, 2, 3}), T - 1.0))
    assert ans.group.members == frozenset({1, 2})
    assert "left [3]" in ans.reasoning


def test_member_who_keeps_walking_stays():
    ans = GeometricReasoner().identify_group(walking_group(), Group(frozenset({1, 2, 3}), T - 1.0))
    assert ans.group.members == frozenset({1, 2, 3})


def test_newcomer_joins_once_walking_with_the_group_not_when_passing_by():
    g = Group(frozenset({1, 2, 3}), T - 1.0)
    joined = walking_track(4, 11.0, 1.6, 1.1, 0.0)  # has walked beside member 2 for 4 s
    passer = walking_track(9, 11.5, -0.9, -1.3, 0.0)  # brushes past, the other way
    ans = GeometricReasoner().identify_group(walking_group(joined, passer), g)
    assert ans.group.members == frozenset({1, 2, 3, 4})
    assert "joined [4]" in ans.reasoning

    # A newcomer who only caught up a second ago is not (yet) a member.
    def catching_up(s):
        return (11.0 + 2.2 * (s - T + 1.0), 1.6) if s < T - 1.0 else (11.0 + 1.1 * (s - T), 1.6)

    ans = GeometricReasoner().identify_group(walking_group(path_track(4, catching_up)), g)
    assert ans.group.members == frozenset({1, 2, 3})


def test_someone_tangled_with_one_member_does_not_join():
    # Member 2 and a stranger step round each other: both slow and veer, close together for
    # seconds, but the stranger does not move like the group.
    g = Group(frozenset({1, 2, 3}), T - 1.0)
    tangled = walking_track(9, 11.4, 1.3, 0.3, -0.3)
    ans = GeometricReasoner().identify_group(walking_group(tangled), g)
    assert 9 not in ans.group.members


def test_late_starter_is_not_dropped():
    # Member 3 stood still until 3 s ago, then walked at the group's pace: it lags 1.5 m
    # behind its old place, and its window velocity differs from the others'.
    def late(s):
        return (9.1 + 1.1 * (max(s, T - 3.0) - T), 0.4)

    scene = Scene(t=T, robot=robot(), tracks=(*walking_group().tracks[:2], path_track(3, late)))
    ans = GeometricReasoner().identify_group(scene, Group(frozenset({1, 2, 3}), T - 1.0))
    assert ans.group.members == frozenset({1, 2, 3})


def test_split_keeps_the_larger_part_and_previous_members_out_of_sight_are_dropped():
    g = Group(frozenset({1, 2, 3, 5, 6}), T - 1.0)
    far = (walking_track(5, 11.0, 9.0, 0.0, 1.2), walking_track(6, 11.0, 9.8, 0.0, 1.2))
    ans = GeometricReasoner().identify_group(walking_group(*far), g)
    assert ans.group.members == frozenset({1, 2, 3})
    ans = GeometricReasoner().identify_group(walking_group(), Group(frozenset({1, 2, 3, 8}), T - 1.0))
    assert ans.group.members == frozenset({1, 2, 3}) and "not visible [8]" in ans.reasoning


def test_group_lost_reseeds():
    g = Group(frozenset({41, 42}), T - 1.0)
    ans = GeometricReasoner().identify_group(walking_group(), g)
    assert ans.group.members == frozenset({1, 2, 3})
    assert ans.reasoning.startswith("previous members not visible")


def test_parameters_from_a_profile_and_errors():
    r = GeometricReasoner(leave_cost=2.5, switch_margin=0.9, predict_s=[0.5])
    assert r.companion.leave_cost == 2.5 and r.cell_params.switch_margin == 0.9
    assert r.cell_params.predict_s == (0.5,)
    with pytest.raises(ConfigError, match="unknown parameter 'leave_cots'"):
        GeometricReasoner(leave_cots=1.0)
    profile = resolve_profile({"reasoners": {"offline": {"backend": "geometric",
                                                         "params": {"join_overlap_s": 3.0}}}}, "offline")
    built = build_reasoner(profile)
    assert isinstance(built, GeometricReasoner) and built.companion.join_overlap_s == 3.0
