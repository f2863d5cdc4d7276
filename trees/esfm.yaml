format: bt_companion/1
description: >-
  ESFM baseline (Ferrer, Garrell & Sanfeliu 2013; Repiso et al. 2020): the same sensing and
  perception as the companion tree, then a social-force particle attracted to a point beside
  the centroid of the group it saw first (membership fixed from then on) and repelled by
  people and obstacles. IdentifyGroup only names that first group: its later answers (and its
  failures) do not change whom the ESFM accompanies, so it sits under FailureIsSuccess and
  writes {seen_group}; SideBySideSFM writes the latched members as {group}, the belief the
  metrics score. Stops when the data is stale, before the first group, or when none of the
  latched members is tracked.
main: ESFM
trees:
  ESFM:
    root:
      type: Selector
      name: AccompanyOrStop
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
            - type: FailureIsSuccess
              name: FirstGroup
              child:
                type: IdentifyGroup
                params: {reasoner: vlm}
                in: {tracks: "{tracks}", robot: "{robot}", obstacles: "{obstacles}"}
                out: {group: "{seen_group}", source: "{group_source}", stats: "{reasoner_stats}"}
            - type: SideBySideSFM
              in: {group: "{seen_group}", tracks: "{tracks}", robot: "{robot}", obstacles: "{obstacles}"}
              out: {command: "{command}", members: "{group}", goal: "{goal}"}
        - {type: Stop, params: {reason: "stale data, no group yet, or the group is not tracked"}}
