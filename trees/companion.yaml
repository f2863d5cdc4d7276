format: bt_companion/1
description: >-
  The companion of Vu & Liu: detect and track people, keep the companion group current
  (reasoner answer while fresh, geometric fallback), report members leaving and joining,
  build the interaction space, choose a cell (reasoner -> geometric -> fixed cell) and
  track it with MPPI-CBF. Stops when the data is stale, the group is lost, or no safe
  command exists. `reasoner: vlm` names a profile of the run config; with no config it
  resolves to the offline geometric reasoner.
main: Companion
trees:
  Companion:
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
              out: {command: "{command}", shield_active: "{shield_active}", stop_reason: "{stop_reason}", best_trajectory: "{best_trajectory}"}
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
