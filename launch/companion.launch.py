"""Launch the companion node with its installed params file.

    ros2 launch bt_companion companion.launch.py
    ros2 launch bt_companion companion.launch.py use_sim_time:=true params_file:=/path/to/mine.yaml

``params_file`` defaults to ``share/bt_companion/config/companion.yaml``; ``use_sim_time``
makes the node tick on /clock (the simulator, a bag played with --clock). On shutdown
launch sends SIGINT, then SIGTERM: the node sends zero velocity on either and exits 0.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.launch_description import LaunchDescription  # (not `from launch import`: ruff takes launch/ for ours)
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description():
    params_file = os.path.join(get_package_share_directory("bt_companion"), "config", "companion.yaml")
    return LaunchDescription([
        DeclareLaunchArgument("use_sim_time", default_value="false",
                              description="tick on /clock (simulator, bag playback) instead of the system clock"),
        DeclareLaunchArgument("params_file", default_value=params_file,
                              description="the node's parameters (ROS 2 params-file format)"),
        Node(
            package="bt_companion",
            executable="companion",
            name="companion",
            output="screen",
            emulate_tty=True,
            parameters=[
                LaunchConfiguration("params_file"),
                {"use_sim_time": ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool)},
            ],
        ),
    ])
