format: bt_companion/1
description: >-
  Ablation "without the CBF" (paper, Table III): the companion tree, except that MPPI runs
  without the CBF cost (w_cbf: 0) and without the CBF shield on the command (shield: false);
  people are then only what the tracking goal and the interaction space keep the robot away
  from. The robot's command gate (run config safety:) is not part of the tree and stays.
  Group identification, membership changes, the interaction space, the cell choice and the
  stop fallbacks are unchanged.
main: CompanionNoCBF
trees:
  CompanionNoCBF:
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
            - type: BuildInteractionSpace
              in: {group: "{group}", tracks: "{tracks}", robot: "{robot}", obstacles: "{obstacles}"}
              out: {space: "{space}"}
            - {type: SubTree, tree: ChooseCell}
            - type: TrackWithMPPICBF
              params: {w_cbf: 0, shield: false}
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
