format: bt_companion/1
description: >-
  Baseline "PP" (People as Planner, Liao et al.; github.com/centiLinda/PeopleAsPlanner): the
  same sensing and perception as the companion; the companion group identified once, only to
  fix the robot's goal (ahead along the group's starting heading); every tick the pedestrian
  who best leads toward that goal (goal heading 1.0, speed 0.5, position 1.0, +0.05 for the
  current leader) is the leader, and the robot drives to the clearest point just behind them
  with the source's social-force law at the leader's speed (every command through the same
  command gate; no CBF, as in the source). `controller: mppi` instead leaves the sub-goal to
  a TrackWithMPPICBF placed after FollowLeader. With nobody to follow the source heads for
  its goal alone and stops there; our goal is a point 100 m ahead that no group walks to, so
  `no_leader: stay` (the robot holds where it is) stands in for "arrived" -- with the
  source's `no_leader: goal` the robot walks on, away from a group that has stopped at the
  end of its walk. {group} is the leader alone (whom it accompanies), the belief the metrics
  score. Stops when the data is stale or before the goal is known. See
  control/people_as_planner.py.
main: PeopleAsPlanner
trees:
  PeopleAsPlanner:
    root:
      type: Selector
      name: FollowLeaderOrStop
      memory: false
      children:
        - type: Sequence
          name: FollowTheLeader
          memory: false
          children:
            - {type: ReadSensors, out: {frame: "{frame}", robot: "{robot}"}}
            - {type: FreshData, name: SensorsFresh, params: {max_age_s: 0.5, stamp_field: stamp},
               in: {value: "{frame}"}}
            - {type: DetectPeople, in: {frame: "{frame}"}, out: {tracks: "{tracks}", obstacles: "{obstacles}"}}
            - type: Selector
              name: GroupUntilGoalFixed
              memory: false
              children:
                - {type: BlackboardCondition, name: GoalFixed, in: {value: "{route_goal}"}}
                - type: IdentifyGroup
                  params: {reasoner: vlm}
                  in: {tracks: "{tracks}", robot: "{robot}", obstacles: "{obstacles}"}
                  out: {group: "{start_group}", source: "{group_source}", stats: "{reasoner_stats}"}
            - type: FollowLeader
              params: {controller: social_force, no_leader: stay}
              in: {group: "{start_group}", tracks: "{tracks}", robot: "{robot}", obstacles: "{obstacles}"}
              out: {goal: "{goal}", leader: "{leader}", members: "{group}", route_goal: "{route_goal}",
                    command: "{command}"}
        - {type: Stop, params: {reason: "stale data or no goal yet"}}
