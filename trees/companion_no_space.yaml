format: bt_companion/1
description: >-
  Ablation "without the interaction space" (paper, Table III): the companion tree, except that
  there is no grid of cells and none of its rules (unsafe or blocked cells, the reasoner's or the
  geometric cell choice, the fixed cell). The goal is the point on a circle around the group's
  centroid (radius: 1.0 m past the farthest member) nearest the robot, facing the group's walk
  (CentroidRadiusGoal). Group identification, membership changes, MPPI-CBF and the stop
  fallbacks are unchanged.
main: CompanionNoSpace
trees:
  CompanionNoSpace:
    root:
      type: Selector
      name: CompanionOrStop
      memory: false
      children:
        - type: Sequence
          name: Accompany
          memory: false
          children:
            - {type: ReadSensors, out: {frame: "{frame}", robot: "{robot}"}}
            - {type: FreshData, name: SensorsFresh, params: {max_age_s: 0.5, stamp_field: stamp},
               in: {value: "{frame}"}}
            - {type: DetectPeople, in: {frame: "{frame}"}, out: {tracks: "{tracks}", obstacles: "{obstacles}"}}
            - type: IdentifyGroup
              params: {reasoner: vlm}
              in: {tracks: "{tracks}", robot: "{robot}", obstacles: "{obstacles}", requery: "{requery}"}
              out: {group: "{group}", source: "{group_source}", stats: "{reasoner_stats}"}
            - type: CheckMembershipChange
              in: {group: "{group}"}
              out: {events: "{membership_events}", change: "{membership_change}", requery: "{requery}"}
            - {type: GroupVisible, in: {group: "{group}", tracks: "{tracks}", robot: "{robot}"}}
            - type: CentroidRadiusGoal
              params: {gap_m: 1.0}
              in: {group: "{group}", tracks: "{tracks}", robot: "{robot}"}
              out: {goal: "{goal}", source: "{cell_source}"}
            - type: TrackWithMPPICBF
              in: {goal: "{goal}", robot: "{robot}", tracks: "{tracks}", obstacles: "{obstacles}"}
              out: {command: "{command}", shield_active: "{shield_active}", stop_reason: "{stop_reason}"}
        - {type: Stop, params: {reason: "stale data, group lost or no safe command"}}
