"""People as Planner: follow the pedestrian who best serves the robot's goal.

The law behind the ``pp`` baseline (skill ``FollowLeader``, tree ``trees/pp.yaml``), kept
apart from py_trees so it is tested alone.

Source: Liao et al., "Following Is All You Need: Robot Crowd Navigation Using People As
Planners" (Vu & Liu's reference [11123734], the "PP" row of their Table I), and its official
code, github.com/centiLinda/PeopleAsPlanner (``sim_ws/src/data_play/scripts/our_robot.py``,
``OurPlanner.predict``, and ``check_visibility.py``). Read and re-written here, not copied.
What the source does, and we do, every step:

1. **History.** The last 25 steps of everyone's (x, y, vx, vy) (the source runs at about
   9 Hz, our tree at 10 Hz); a person's trajectory is their rows among those steps.
2. **Leader score**, for each person in view who is not occluded:
   ``1.0 * goal + 0.5 * velocity + 1.0 * position``, and ``+0.05`` for the current leader so
   the choice does not flicker.

   * goal: the cosine between the person's mean velocity over their last 10 rows and the
     direction from them to the robot's goal; -10 when it is under 0.5 (the source's comment
     says 45 degrees, its code uses 0.5, i.e. 60 degrees: we follow the code) or undefined;
   * velocity: their mean speed over the last 10 rows against an ideal 1.4 m/s,
     ``max(0, 1 - |s - 1.4| / 1.4)``; under 0.6 m/s ``(s - 1.4) / 1.4``; under 0.1 m/s -10
     (a standing person plans nothing);
   * position: with ``c`` the cosine between robot->person and robot->goal and ``d`` their
     distance, ``(c + max(0, 1 - d / 10)) / 2`` when ``c >= 0.5``, else -1.75 (behind).
3. **Leader.** The best score, if any score is positive and the robot is more than 1 m from
   its goal; else there is no leader and the robot heads for its goal. When the leader walks
   in a group (the source's greedy grouping: within 2 m and 0.5 m/s of the first member
   found), the group's member nearest the robot becomes the leader instead, if they are
   visible and scored positive.
4. **Sub-goal.** Candidates 0.8 m from the leader toward the robot, the robot->leader
   direction turned by -90..90 degrees in 2-degree steps; the one farthest from everyone
   else wins; if even that is within 2 m of someone, it is pushed out from the leader by
   ``2 / clearance``.

Where we depart, and why:

* **The robot's goal.** The source navigates to a given goal; our robot accompanies a group
  and has none. Its goal is a point ``goal_distance_m`` (100 m) ahead of the companion
  group's centre along the direction the group walked at the start: the way its centre
  moved over its first ``heading_travel_m`` (1 m) after it was first identified
  (IdentifyGroup, the same perception as every tree; used for this and nothing else). That
  is the destination the robot would have been given had it known where the group was
  going at the start, and far enough that the scores see a direction rather than a point
  (the scenarios are under 50 m long).
* **Tracking.** As in the source, the robot drives to the sub-goal with its social-force law
  (``social_force_velocity``) at the leader's speed, or 2 m/s to catch up beyond 1.5 m, or
  1.4 m/s with no leader. That speed rule is what keeps the robot *behind* its leader (it
  cannot close a gap at the leader's own speed); a tracker that reaches the sub-goal, which
  is often beside the leader, brings the robot level with them, where the leader scores
  "behind" and is dropped. Our additions: the robot turns to face its goal (the source's
  robot has no heading; our base's limits are tighter sideways and backward), and, like
  every command here, it passes the command gate (speed limits, the
  stop radius); there is no CBF, as in the source. ``controller: mppi`` instead leaves the
  sub-goal to the MPPI-CBF downstream (no speed rule: the comparison then isolates the
  leader choice). When there is no leader, the source's goal is far away: the sub-goal is
  then a point ``default_lookahead_m`` toward the goal.
* **Nobody to follow.** The source then heads for its goal alone, and stops there. Our goal
  is a point no group walks to: when the group stops at the end of its walk (standing
  people never lead), the robot walks on, away from it. ``no_leader: stay`` keeps the robot
  where it is instead (what the source does once it has arrived). The setting's default is
  the source's ``goal``; ``trees/pp.yaml`` sets ``stay``, because with ``goal`` most
  episodes fail only after the group has reached the end of its walk.
* **Visibility.** The source tests each person's line of sight with a spherical-flipping
  visible region over the laser scan and the other people inflated by 0.5 m. We test the
  segment robot->person against the other people inflated by 0.5 m and against the
  obstacle points (those within 1.5 m of a person dropped, as the source drops them from
  the scan); the people our perception does not see are not in the tracks at all.
* **Ties.** Where candidate sub-goals are equally clear (nobody else near), the source
  takes the first (the -90 degree one, beside the leader); we take the one nearest straight
  back toward the robot. A clearance of under 0.1 m is taken as 0.1 m in the push, which
  the source would divide by.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from bt_companion.control.person_following import points_2d
from bt_companion.model import RobotState, Track, VelocityCommand, wrap_angle
from bt_companion.settings import check_settings, setting

#: what drives the robot to the sub-goal
CONTROLLERS = ("social_force", "mppi")
#: what the robot does when nobody qualifies as leader
NO_LEADER = ("goal", "stay")
#: the source's score for "does not qualify" (heading off the goal, standing still)
DISQUALIFIED = -10.0
#: below this clearance the push-out factor ``min_clearance_m / clearance`` is not trusted
_MIN_PUSH_CLEARANCE_M = 0.1
#: obstacle points this close to a person are that person's own returns (the source's 1.5 m)
_POINTS_NEAR_PERSON_M = 1.5
#: an obstacle point this close to the line of sight blocks it
_POINT_BLOCKS_M = 0.1


@dataclass(frozen=True)
class PeopleAsPlannerConfig:
    """The source's weights and thresholds (defaults are its values) and our goal's placement."""

    weight_goal: float = setting(1.0, "weight of the goal-heading score", minimum=0.0)
    weight_velocity: float = setting(0.5, "weight of the speed score", minimum=0.0)
    weight_position: float = setting(1.0, "weight of the position score", minimum=0.0)
    current_leader_bonus: float = setting(0.05, "score bonus of the current leader (against flicker)",
                                          minimum=0.0)
    history_steps: int = setting(25, "steps of history kept per person", minimum=1, maximum=1000)
    score_steps: int = setting(10, "latest steps averaged for the heading and speed scores", minimum=1,
                               maximum=1000)
    ideal_speed_mps: float = setting(1.4, "speed that scores 1 (m/s)", above=0.0)
    min_speed_mps: float = setting(0.6, "below this mean speed the speed score turns negative (m/s)",
                                   minimum=0.0)
    stationary_speed_mps: float = setting(0.1, "below this mean speed a person is never the leader (m/s)",
                                          minimum=0.0)
    heading_cos_min: float = setting(0.5, "a person heading off the goal by more than acos(this) is "
                                          "disqualified", minimum=-1.0, maximum=1.0)
    position_cos_min: float = setting(0.5, "a person off the robot's goal direction by more than acos(this) "
                                           "counts as behind", minimum=-1.0, maximum=1.0)
    position_penalty: float = setting(-1.75, "position score of a person behind the robot", maximum=0.0)
    robot_range_m: float = setting(10.0, "distance at which the position score's nearness term is 0 (m)",
                                   above=0.0)
    view_range_m: float = setting(15.0, "people farther than this are ignored (m)", above=0.0)
    occlusion_radius_m: float = setting(0.5, "people are inflated by this for the line-of-sight test (m)",
                                        minimum=0.0)
    group_distance_m: float = setting(2.0, "a person this close to a group's first member ... (m)", minimum=0.0)
    group_speed_diff_mps: float = setting(0.5, "... and whose velocity differs from theirs by at most this "
                                               "walks in their group (m/s)", minimum=0.0)
    follow_distance_m: float = setting(0.8, "sub-goal distance from the leader (m)", above=0.0)
    candidate_range_deg: int = setting(90, "sub-goal candidates span +/- this around the robot->leader "
                                           "direction (deg)", minimum=0, maximum=180)
    candidate_step_deg: int = setting(2, "angle between sub-goal candidates (deg)", minimum=1, maximum=90)
    min_clearance_m: float = setting(2.0, "a sub-goal nearer anyone than this is pushed out from the "
                                          "leader (m)", minimum=0.0)
    goal_reached_m: float = setting(1.0, "within this of its goal the robot follows no one (m)", minimum=0.0)
    goal_distance_m: float = setting(100.0, "the robot's goal lies this far ahead of the companion group's "
                                            "starting centre, along its starting heading (m; ours)",
                                     above=0.0)
    heading_travel_m: float = setting(1.0, "the group's starting heading is the way its centre moved over its "
                                           "first this many metres (m; ours)", above=0.0)
    default_lookahead_m: float = setting(3.0, "with no leader, the sub-goal is this far toward the goal "
                                              "(m; ours)", above=0.0)
    controller: str = setting("social_force", "what drives to the sub-goal: the source's social-force law at "
                                              "its speeds (social_force), or the MPPI-CBF downstream (mppi)",
                              choices=CONTROLLERS)
    catchup_distance_m: float = setting(1.5, "farther than this from the leader the robot hurries (m)",
                                        minimum=0.0)
    catchup_speed_mps: float = setting(2.0, "speed while hurrying to the leader (m/s; the gate clamps it to "
                                            "the robot's limit)", above=0.0)
    cruise_speed_mps: float = setting(1.4, "speed with no leader, toward the goal (m/s)", above=0.0)
    sf_strength: float = setting(1.5, "social force: repulsion strength A (m/s)", minimum=0.0)
    sf_range_m: float = setting(1.0, "social force: repulsion range B (m)", above=0.0)
    sf_robot_radius_m: float = setting(1.0, "social force: the robot's radius (m)", minimum=0.0)
    sf_person_radius_m: float = setting(0.5, "social force: a person's radius (m)", minimum=0.0)
    sf_obstacle_gain: float = setting(0.3, "social force: obstacle repulsion relative to A (the source's 3 x "
                                           "0.1)", minimum=0.0)
    yaw_gain: float = setting(1.5, "turn to face the robot's goal (1/s; ours: the source's robot has no "
                                   "heading)", minimum=0.0, maximum=10.0)
    no_leader: str = setting("goal", "with no leader: head for the goal alone (goal, the source) or stay "
                                     "where the robot is (stay, ours)", choices=NO_LEADER)

    def __post_init__(self) -> None:
        check_settings(self)
        if self.score_steps > self.history_steps:
            raise ValueError(f"PeopleAsPlannerConfig.score_steps: {self.score_steps} is more than "
                             f"history_steps={self.history_steps}")


Row = tuple[float, float, float, float]  # x, y, vx, vy


@dataclass(frozen=True)
class LeaderScore:
    """One person's score terms and their weighted total (bonus included)."""

    goal: float
    velocity: float
    position: float
    total: float


@dataclass(frozen=True)
class LeaderStep:
    """One decision: the sub-goal, the leader (None: heading for the goal) and the scores."""

    subgoal: np.ndarray
    leader_id: int | None
    mode: str  # "leader" | "goal" or "stay" (no leader qualified, or the goal is reached: ``no_leader``)
    scores: dict[int, LeaderScore] = field(default_factory=dict)
    occluded: frozenset[int] = frozenset()
    speed: float = 0.0  # the source's preferred speed to the sub-goal (m/s)


def _unit(v: np.ndarray) -> np.ndarray | None:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else None


def goal_score(trajectory: list[Row], goal: np.ndarray, config: PeopleAsPlannerConfig) -> float:
    """Cosine of (mean recent velocity, person->goal), or DISQUALIFIED under ``heading_cos_min``."""
    recent = trajectory[-config.score_steps:]
    heading = _unit(np.array([sum(r[2] for r in recent), sum(r[3] for r in recent)]))
    to_goal = _unit(goal - np.array(trajectory[-1][:2]))
    if heading is None or to_goal is None:
        return DISQUALIFIED
    cos = float(heading @ to_goal)
    return cos if cos >= config.heading_cos_min else DISQUALIFIED


def velocity_score(trajectory: list[Row], config: PeopleAsPlannerConfig) -> float:
    """How near the mean recent speed is to the ideal; negative when slow, DISQUALIFIED when standing."""
    recent = trajectory[-config.score_steps:]
    speed = sum(math.hypot(r[2], r[3]) for r in recent) / len(recent)
    ideal = config.ideal_speed_mps
    if speed < config.min_speed_mps:
        return DISQUALIFIED if speed < config.stationary_speed_mps else (speed - ideal) / ideal
    return max(0.0, 1.0 - abs(speed - ideal) / ideal)


def position_score(person_xy: np.ndarray, robot_xy: np.ndarray, goal: np.ndarray,
                   config: PeopleAsPlannerConfig) -> float:
    """Ahead of the robot toward its goal and near scores up to 1; behind scores ``position_penalty``."""
    to_person = person_xy - robot_xy
    distance = float(np.linalg.norm(to_person))
    direction, to_goal = _unit(to_person), _unit(goal - robot_xy)
    if direction is None or to_goal is None:
        return config.position_penalty
    cos = float(direction @ to_goal)
    if cos < config.position_cos_min:
        return config.position_penalty
    return (cos + max(0.0, 1.0 - distance / config.robot_range_m)) / 2.0


def leader_scores(trajectories: dict[int, list[Row]], robot_xy: np.ndarray, goal: np.ndarray,
                  previous_leader: int | None, config: PeopleAsPlannerConfig,
                  exclude: frozenset[int] = frozenset()) -> dict[int, LeaderScore]:
    """Every candidate's score terms and total; ``previous_leader`` gets the bonus; ``exclude`` none."""
    out: dict[int, LeaderScore] = {}
    for pid, traj in trajectories.items():
        if pid in exclude or not traj:
            continue
        g = goal_score(traj, goal, config)
        v = velocity_score(traj, config)
        p = position_score(np.array(traj[-1][:2]), robot_xy, goal, config)
        total = config.weight_goal * g + config.weight_velocity * v + config.weight_position * p
        if pid == previous_leader:
            total += config.current_leader_bonus
        out[pid] = LeaderScore(g, v, p, total)
    return out


def greedy_groups(tracks: tuple[Track, ...], config: PeopleAsPlannerConfig) -> list[list[Track]]:
    """The source's grouping: each unvisited person takes every unvisited one near them in place and velocity.

    Not transitive (a group is its first member and those similar to *them*); groups of one
    are dropped.
    """
    groups: list[list[Track]] = []
    visited: set[int] = set()
    for a in tracks:
        if a.id in visited:
            continue
        visited.add(a.id)
        group = [a]
        for b in tracks:
            if b.id in visited:
                continue
            if (float(np.linalg.norm(a.position - b.position)) <= config.group_distance_m
                    and float(np.linalg.norm(a.velocity - b.velocity)) <= config.group_speed_diff_mps):
                group.append(b)
                visited.add(b.id)
        if len(group) > 1:
            groups.append(group)
    return groups


def _segment_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of each of ``points`` (K, 2) to the segment a-b."""
    ab = b - a
    denom = float(ab @ ab)
    if denom <= 1e-12:
        return np.linalg.norm(points - a[None, :], axis=1)
    s = np.clip(((points - a[None, :]) @ ab) / denom, 0.0, 1.0)
    return np.linalg.norm(points - (a[None, :] + s[:, None] * ab[None, :]), axis=1)


def occluded(robot_xy: np.ndarray, tracks: tuple[Track, ...], obstacles: np.ndarray | None,
             config: PeopleAsPlannerConfig) -> frozenset[int]:
    """IDs whose line of sight from the robot passes another person (inflated) or an obstacle point."""
    hidden: set[int] = set()
    positions = np.array([tr.position for tr in tracks]).reshape(-1, 2)
    pts = points_2d(obstacles)
    if len(pts) and len(positions):
        near = np.min(np.linalg.norm(pts[:, None, :] - positions[None, :, :], axis=2), axis=1)
        pts = pts[near > _POINTS_NEAR_PERSON_M]
    for i, tr in enumerate(tracks):
        others = np.delete(positions, i, axis=0)
        by_person = len(others) > 0 and bool(
            np.any(_segment_distances(others, robot_xy, tr.position) < config.occlusion_radius_m))
        by_obstacle = len(pts) > 0 and bool(np.any(_segment_distances(pts, robot_xy, tr.position) < _POINT_BLOCKS_M))
        if by_person or by_obstacle:
            hidden.add(tr.id)
    return frozenset(hidden)


def subgoal_behind(leader_xy: np.ndarray, robot_xy: np.ndarray, others_xy: np.ndarray,
                   config: PeopleAsPlannerConfig) -> np.ndarray:
    """The clearest point ``follow_distance_m`` from the leader on the robot's side, pushed out if crowded."""
    toward = _unit(leader_xy - robot_xy)
    if toward is None:
        return leader_xy.copy()
    others = np.asarray(others_xy, dtype=float).reshape(-1, 2)
    rng, step = config.candidate_range_deg, config.candidate_step_deg
    best: tuple[float, float, np.ndarray] | None = None  # (clearance, -|angle|, point)
    for deg in range(-rng, rng + 1, step):
        a = math.radians(deg)
        c, s = math.cos(a), math.sin(a)
        turned = np.array([c * toward[0] - s * toward[1], s * toward[0] + c * toward[1]])
        point = leader_xy - config.follow_distance_m * turned
        clearance = float(np.min(np.linalg.norm(others - point[None, :], axis=1))) if len(others) else math.inf
        key = (clearance, -abs(deg))
        if best is None or key > best[:2]:
            best = (clearance, -abs(deg), point)
    assert best is not None
    clearance, _, point = best
    if clearance < config.min_clearance_m:
        scale = config.min_clearance_m / max(clearance, _MIN_PUSH_CLEARANCE_M)
        point = leader_xy + scale * (point - leader_xy)
    return point


def social_force_velocity(subgoal: np.ndarray, robot_xy: np.ndarray, robot_velocity: np.ndarray, speed: float,
                          people_xy: np.ndarray, obstacles: np.ndarray | None,
                          config: PeopleAsPlannerConfig) -> np.ndarray:
    """The source's base controller: the odom velocity toward ``subgoal`` at ``speed``, pushed by the nearest.

    Desired velocity toward the sub-goal at ``speed``, plus ``A exp((r_robot + r_person - d) / B)``
    away from the *nearest* person only and ``0.3 A exp((r_robot - d) / B)`` away from the
    nearest obstacle point, added to the current velocity's correction (gain 1) and clipped
    to ``speed``. The source's obstacles are line segments of a known map; ours are the
    perceived obstacle points.
    """
    cfg = config
    to_goal = subgoal - robot_xy
    distance = float(np.linalg.norm(to_goal))
    desired = to_goal / distance * speed if distance > 1e-9 else np.zeros(2)
    push = np.zeros(2)
    people = np.asarray(people_xy, dtype=float).reshape(-1, 2)
    if len(people):
        away = robot_xy[None, :] - people
        d = np.linalg.norm(away, axis=1)
        d = np.where(d > 1e-9, d, np.inf)  # the source skips a person exactly on the robot
        i = int(np.argmin(d))
        if math.isfinite(float(d[i])):
            push += cfg.sf_strength * math.exp((cfg.sf_robot_radius_m + cfg.sf_person_radius_m - d[i])
                                               / cfg.sf_range_m) * away[i] / d[i]
    pts = points_2d(obstacles)
    if len(pts):
        away = robot_xy[None, :] - pts
        d = np.linalg.norm(away, axis=1)
        i = int(np.argmin(d))
        if d[i] > 1e-9:
            push += cfg.sf_obstacle_gain * cfg.sf_strength * math.exp((cfg.sf_robot_radius_m - d[i])
                                                                      / cfg.sf_range_m) * away[i] / d[i]
    velocity = robot_velocity + (desired - robot_velocity) + push
    norm = float(np.linalg.norm(velocity))
    return velocity * (speed / norm) if norm > speed else velocity


def social_force_command(robot: RobotState, step: LeaderStep, tracks: tuple[Track, ...],
                         obstacles: np.ndarray | None, goal: np.ndarray,
                         config: PeopleAsPlannerConfig) -> VelocityCommand:
    """The body-frame command for ``step``: the source's velocity, the robot facing its goal.

    Everyone in view pushes (the leader too, as in the source). The source's robot has no
    heading; ours turns to face its goal (the way the group set off), a steady heading along
    which the base's forward limits apply, rather than its velocity, which flips whenever the
    leader's push wins and would spin the robot round.
    """
    robot_xy = robot.position
    people = np.array([tr.position for tr in tracks
                       if float(np.linalg.norm(tr.position - robot_xy)) < config.view_range_m]).reshape(-1, 2)
    v = social_force_velocity(step.subgoal, robot_xy, np.array(robot.world_velocity()), step.speed, people,
                              obstacles, config)
    c, s = math.cos(robot.yaw), math.sin(robot.yaw)
    vx, vy = c * v[0] + s * v[1], -s * v[0] + c * v[1]
    to_goal = np.asarray(goal, dtype=float) - robot_xy
    wz = config.yaw_gain * wrap_angle(math.atan2(to_goal[1], to_goal[0]) - robot.yaw) \
        if float(np.linalg.norm(to_goal)) > 1e-6 else 0.0
    return VelocityCommand(float(vx), float(vy), float(wz))


class StartingHeading:
    """The robot's goal from the companion group: ahead of its centre, the way it first walked.

    The direction is the members' mean displacement from where each was first seen, once it
    is ``heading_travel_m`` long: one instant's mean velocity is too noisy for a goal 100 m
    away (members start at different moments and sway as they fall into step), the first
    metre walked is not. Per member, so a member seen late does not shift the centre.
    """

    def __init__(self, config: PeopleAsPlannerConfig) -> None:
        self.config = config
        self.start: dict[int, np.ndarray] = {}

    def update(self, members: tuple[Track, ...]) -> np.ndarray | None:
        """The goal once the members in view have moved far enough; None until then."""
        moves = []
        for tr in members:
            first = self.start.setdefault(tr.id, tr.position)
            moves.append(tr.position - first)
        if not moves:
            return None
        moved = np.mean(moves, axis=0)
        direction = _unit(moved)
        if direction is None or float(np.linalg.norm(moved)) < self.config.heading_travel_m:
            return None
        centre = np.mean([tr.position for tr in members], axis=0)
        return centre + self.config.goal_distance_m * direction


class PeopleAsPlanner:
    """The leader follower's memory: the history buffer, the current leader and the goal.

    Call ``observe(robot_xy, tracks)`` once a tick (it keeps the history), set ``goal`` once
    it is known, then ``plan(robot_xy, tracks, obstacles)`` for the tick's sub-goal. As in
    the source, the bonus stays with the last leader followed through steps without one.
    """

    def __init__(self, config: PeopleAsPlannerConfig | None = None) -> None:
        self.config = config or PeopleAsPlannerConfig()
        self.goal: np.ndarray | None = None
        self.previous_leader: int | None = None  # the last one followed: it gets the bonus
        self._history: deque[dict[int, Row]] = deque(maxlen=self.config.history_steps)

    def observe(self, robot_xy: np.ndarray, tracks: tuple[Track, ...]) -> None:
        """Append this step's people in view range to the history (oldest steps drop off)."""
        robot_xy = np.asarray(robot_xy, dtype=float)
        self._history.append({tr.id: (tr.x, tr.y, tr.vx, tr.vy) for tr in tracks
                              if float(np.linalg.norm(tr.position - robot_xy)) < self.config.view_range_m})

    def trajectories(self, ids: frozenset[int]) -> dict[int, list[Row]]:
        """Each of ``ids``'s rows over the kept history, oldest first (the people in view now)."""
        out: dict[int, list[Row]] = {pid: [] for pid in sorted(ids)}
        for step in self._history:
            for pid, row in step.items():
                if pid in out:
                    out[pid].append(row)
        return out

    def plan(self, robot_xy: np.ndarray, tracks: tuple[Track, ...],
             obstacles: np.ndarray | None = None) -> LeaderStep:
        """This step's sub-goal: behind the best-scoring leader, or toward the goal when none qualifies."""
        if self.goal is None:
            raise RuntimeError("PeopleAsPlanner.plan before its goal was set")
        cfg = self.config
        robot_xy = np.asarray(robot_xy, dtype=float)
        goal = self.goal
        seen = tuple(tr for tr in tracks if float(np.linalg.norm(tr.position - robot_xy)) < cfg.view_range_m)
        hidden = occluded(robot_xy, seen, obstacles, cfg)
        scores = leader_scores(self.trajectories(frozenset(tr.id for tr in seen)), robot_xy, goal,
                               self.previous_leader, cfg, exclude=hidden)
        to_goal = float(np.linalg.norm(goal - robot_xy))
        if not scores or max(s.total for s in scores.values()) <= 0.0 or to_goal <= cfg.goal_reached_m:
            if cfg.no_leader == "stay":
                return LeaderStep(robot_xy.copy(), None, "stay", scores, hidden, speed=0.0)
            direction = _unit(goal - robot_xy)
            sub = goal.copy() if direction is None else robot_xy + min(to_goal, cfg.default_lookahead_m) * direction
            return LeaderStep(sub, None, "goal", scores, hidden, speed=cfg.cruise_speed_mps)
        leader = max(sorted(scores), key=lambda pid: scores[pid].total)
        for group in greedy_groups(seen, cfg):
            if any(tr.id == leader for tr in group):
                nearest = min(group, key=lambda tr: float(np.linalg.norm(tr.position - robot_xy)))
                if nearest.id != leader and nearest.id not in hidden and scores[nearest.id].total > 0.0:
                    leader = nearest.id
                break
        self.previous_leader = leader
        lead = next(tr for tr in seen if tr.id == leader)
        others = np.array([tr.position for tr in seen if tr.id != leader]).reshape(-1, 2)
        far = float(np.linalg.norm(lead.position - robot_xy)) > cfg.catchup_distance_m
        return LeaderStep(subgoal_behind(lead.position, robot_xy, others, cfg), leader, "leader", scores, hidden,
                          speed=cfg.catchup_speed_mps if far else lead.speed)


__all__ = [
    "CONTROLLERS",
    "DISQUALIFIED",
    "NO_LEADER",
    "LeaderScore",
    "LeaderStep",
    "PeopleAsPlanner",
    "PeopleAsPlannerConfig",
    "StartingHeading",
    "goal_score",
    "greedy_groups",
    "leader_scores",
    "occluded",
    "position_score",
    "social_force_command",
    "social_force_velocity",
    "subgoal_behind",
    "velocity_score",
]
