format: bt_companion/1
description: >-
  Baseline that exercises the simulator end to end: read the sensors, detect and track
  people, drive beside the nearest one; stop when nobody is there.
main: FollowNearest
trees:
  FollowNearest:
    root:
      type: Sequence
      memory: false
      children:
        - {type: ReadSensors, out: {frame: "{frame}", robot: "{robot}"}}
        - {type: DetectPeople, in: {frame: "{frame}"}, out: {tracks: "{tracks}", obstacles: "{obstacles}"}}
        - type: Selector
          memory: false
          children:
            - {type: FollowNearest, params: {offset_m: 1.0}, in: {tracks: "{tracks}", robot: "{robot}"},
               out: {command: "{command}"}}
            - {type: Stop, params: {reason: nobody to follow}}
