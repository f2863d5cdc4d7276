# Parameters of the companion node, in the ROS 2 params-file format:
#   ros2 run bt_companion companion --ros-args --params-file share/bt_companion/config/companion.yaml
# launch/companion.launch.py loads it (installed at share/bt_companion/config/companion.yaml).
# The node declares each one with a description, type and range (`ros2 param describe /companion
# rate_hz`); all are read-only at run time except rate_hz and reasoner (`ros2 param set`).
# The values here are the defaults; a test keeps this file and the declarations equal.
companion:
  ros__parameters:
    tree: companion      # tree file, or the name of an installed tree (trees/NAME.yaml)
    config: ""           # run config YAML (reasoners:, safety:, control:, plugins:); empty: none
    reasoner: ""         # profile behind the trees' `vlm` role (or offline); live
    rate_hz: 10.0        # tick rate (Hz), 1 .. 100, period below safety command_timeout_s; live
    decisions: ""        # decision log (JSONL); empty: $ROS_LOG_DIR or ~/.ros/log, bt_companion/decisions.jsonl
    sensor_x: 0.0        # LiDAR mount on the base (m, rad)
    sensor_y: 0.0
    sensor_z: 0.4
    sensor_yaw: 0.0
    stamped_cmd: false   # true: geometry_msgs/TwistStamped on cmd_vel (Jazzy's diff_drive_controller)
    cmd_frame_id: base_link  # header.frame_id of a stamped command
