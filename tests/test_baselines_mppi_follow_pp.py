"""The mppi_follow and pp baselines in the sim: they load, tick, walk with someone, and what they fail at.

Both start like the companion (the same sensing, perception and IdentifyGroup); then
mppi_follow keeps to the one member nearest the robot at the start, and pp to whichever
pedestrian leads best toward the way the group set off. In s3 that person is member 3,
the one who leaves: the paper's failure of both ("MPPI and PP followed the departing
individual").
"""

from __future__ import annotations

from typing import Any, ClassVar

import pytest
from py_trees.common import Status

from bt_companion.sim.runner import run_episode
from bt_companion.skills.follow_leader import FollowLeader
from bt_companion.skills.follow_person import FollowPerson
from bt_companion.tree.registry import SkillRegistry


class _SeenFollowPerson(FollowPerson):
    """FollowPerson that remembers each tick's (time, target, status)."""

    seen: ClassVar[list[tuple[float, int | None, str]]] = []

    def update(self) -> Status:
        status = super().update()
        type(self).seen.append((self.clock.now(), self.follower.target_id, self.feedback_message))
        return status


class _SeenFollowLeader(FollowLeader):
    """FollowLeader that remembers each tick's (time, leader, robot goal)."""

    seen: ClassVar[list[tuple[float, int | None, Any]]] = []

    def update(self) -> Status:
        status = super().update()
        type(self).seen.append((self.clock.now(), self.planner.previous_leader, self.planner.goal))
        return status


def _registry() -> SkillRegistry:
    registry = SkillRegistry.from_entry_points()
    registry.extend(SkillRegistry.from_classes({"FollowPerson": _SeenFollowPerson, "FollowLeader": _SeenFollowLeader}))
    return registry


@pytest.mark.slow
def test_mppi_follow_keeps_to_the_member_nearest_at_the_start_and_walks_with_them() -> None:
    _SeenFollowPerson.seen.clear()
    result = run_episode("s3_member_leaves", "mppi_follow", seed=0, perception="oracle", duration_s=8.0,
                         registry=_registry())
    assert result["tree"] == "MPPIFollow" and result["ticks"] >= 75
    targets = {target for _, target, _ in _SeenFollowPerson.seen if target is not None}
    assert targets == {3}  # member 3 starts nearest the robot (1.4 m; 1 and 2 are 2.1 and 2.8 m away)
    assert result["collision"] is False and result["min_person_distance_m"] >= 1.0 - 0.05  # the CBF radius
    assert result["robot_distance_m"] > 6.0  # walked along, about as far as the group (1.1 m/s)
    assert result["comfortable_distance_m"] < 2.0 and result["lag_max_s"] == 0.0


@pytest.mark.slow
def test_pp_leads_off_behind_a_companion_member_the_way_the_group_set_off() -> None:
    _SeenFollowLeader.seen.clear()
    result = run_episode("s3_member_leaves", "pp", seed=0, perception="oracle", duration_s=8.0,
                         registry=_registry())
    assert result["tree"] == "PeopleAsPlanner" and result["ticks"] >= 75
    goals = [goal for _, _, goal in _SeenFollowLeader.seen if goal is not None]
    assert goals and abs(goals[-1][1]) < 10.0 and goals[-1][0] > 90.0  # 100 m ahead along +x, give or take
    leaders = [leader for t, leader, _ in _SeenFollowLeader.seen if t > 4.0]
    assert leaders and set(leaders) <= {1, 2, 3}  # never the passer-by
    assert result["collision"] is False
    assert result["robot_distance_m"] > 6.0 and result["lag_max_s"] < 2.0


@pytest.mark.slow
@pytest.mark.parametrize("tree", ["mppi_follow", "pp"])
def test_both_baselines_follow_the_member_who_leaves_in_s3(tree: str) -> None:
    result = run_episode("s3_member_leaves", tree, seed=0, perception="oracle", duration_s=20.0)
    assert "followed_leaver" in result["failure_labels"]  # the paper's observed failure
    assert result["collision"] is False
