format: bt_companion/1
description: >-
  Ablation "without group detection" (paper, Table III): the companion tree, except that the
  group is identified once, at the start, and then frozen (IdentifyGroup freeze: true): the
  first group named is kept for the rest of the run, its members as long as they are tracked;
  nobody is asked again, so a member who walks off stays in the group while tracked and a
  newcomer is never added. Membership changes are still reported but change nothing. The
  interaction space, the cell choice, MPPI-CBF and the stop fallbacks are unchanged.
main: CompanionNoGroupDetection
trees:
  CompanionNoGroupDetection:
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
              params: {reasoner: vlm, freeze: true}
              in: {tracks: "{tracks}", robot: "{robot}", obstacles: "{obstacles}", requery: "{requery}"}
              out: {group: "{group}", source: "{group_source}", stats: "{reasoner_stats}"}
            - type: CheckMembershipChange
              in: {group: "{group}"}
              out: {events: "{membership_events}", change: "{membership_change}", requery: "{requery}"}
            - {type: GroupVisible, in: {group: "{group}", tracks: "{tracks}", robot: "{robot}"}}
            - type: BuildInteractionSpace
              in: {group: "{group}", tracks: "{tracks}", robot: "{robot}", obstacles: "{obstacles}"}
              out: {space: "{space}"}
            - {type: SubTree, tree: ChooseCell}
            - type: TrackWithMPPICBF
              in: {goal: "{goal}", robot: "{robot}", tracks: "{tracks}", obstacles: "{obstacles}"}
              out: {command: "{command}", shield_active: "{shield_active}", stop_reason: "{stop_reason}"}
        - {type: Stop, params: {reason: "stale data, group lost or no safe command"}}

  ChooseCell:
    description: reasoner cell while fresh, else the geometric reasoner's (inside SelectCell), else a fixed cell
    root:
      type: Selector
      memory: false
      children:
        - type: SelectCell
          params: {reasoner: vlm}
          in: {space: "{/space}", group: "{/group}", tracks: "{/tracks}", robot: "{/robot}",
               obstacles: "{/obstacles}", requery: "{/requery}"}
          out: {goal: "{/goal}", cell: "{/cell}", source: "{/cell_source}", stats: "{/reasoner_stats}"}
        - type: FixedCell
          params: {row: 1, col: -3}
          in: {space: "{/space}"}
          out: {goal: "{/goal}", cell: "{/cell}", source: "{/cell_source}"}
