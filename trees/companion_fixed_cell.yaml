format: bt_companion/1
description: >-
  Ablation "without the VLM for the companion position" (paper, Table III): the companion
  tree, except that the cell is always the same (row, col) of the interaction space. Group
  identification, membership changes, MPPI-CBF and the stop fallbacks are unchanged.
main: CompanionFixedCell
trees:
  CompanionFixedCell:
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
              in: {goal: "{goal}", robot: "{robot}", tracks: "{tracks}", obstacles: "{obstacles}"}
              out: {command: "{command}", shield_active: "{shield_active}", stop_reason: "{stop_reason}"}
        - {type: Stop, params: {reason: "stale data, group lost or no safe command"}}

  ChooseCell:
    description: always the same cell (row 1 = the right-hand side, third column from the front)
    root:
      type: FixedCell
      params: {row: 1, col: -3}
      in: {space: "{/space}"}
      out: {goal: "{/goal}", cell: "{/cell}", source: "{/cell_source}"}
