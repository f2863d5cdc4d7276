format: bt_companion/1
description: >-
  Baseline "MPPI (individual following)" of Vu & Liu: the same sensing and perception as the
  companion; the companion group identified once, only to choose the target (the member
  nearest the robot then); from then on that one person is followed at a fixed offset with
  the companion's MPPI-CBF, and everyone else is only an obstacle. No group, no membership,
  no interaction space. Stops when the data is stale, before a target is chosen, when the
  target is lost, or when no safe command exists. {group} is the target alone (whom it
  accompanies), the belief the metrics score. See control/person_following.py.
main: MPPIFollow
trees:
  MPPIFollow:
    root:
      type: Selector
      name: FollowOrStop
      memory: false
      children:
        - type: Sequence
          name: FollowOnePerson
          memory: false
          children:
            - {type: ReadSensors, out: {frame: "{frame}", robot: "{robot}"}}
            - {type: FreshData, name: SensorsFresh, params: {max_age_s: 0.5, stamp_field: stamp},
               in: {value: "{frame}"}}
            - {type: DetectPeople, in: {frame: "{frame}"}, out: {tracks: "{tracks}", obstacles: "{obstacles}"}}
            - type: Selector
              name: GroupUntilTargetChosen
              memory: false
              children:
                - {type: BlackboardCondition, name: TargetChosen, in: {value: "{target}"}}
                - type: IdentifyGroup
                  params: {reasoner: vlm}
                  in: {tracks: "{tracks}", robot: "{robot}", obstacles: "{obstacles}"}
                  out: {group: "{start_group}", source: "{group_source}", stats: "{reasoner_stats}"}
            - type: FollowPerson
              params: {offset_back_m: 0.0, offset_side_m: 1.2}
              in: {group: "{start_group}", tracks: "{tracks}", robot: "{robot}", obstacles: "{obstacles}"}
              out: {goal: "{goal}", target: "{target}", members: "{group}", status: "{follow_status}"}
            - type: TrackWithMPPICBF
              in: {goal: "{goal}", robot: "{robot}", tracks: "{tracks}", obstacles: "{obstacles}"}
              out: {command: "{command}", shield_active: "{shield_active}", stop_reason: "{stop_reason}"}
        - {type: Stop, params: {reason: "stale data, no target or no safe command"}}
