"""Post-test analysis: a recorded bag played back with /clock, the predictor on sim time,
and optionally a recorder that re-records measurement and new prediction.

    ros2 launch vbi_ros replay.launch.py bag:=/path/to/bag [rate:=1.0] [record:=false]
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

CONFIG = os.path.join(get_package_share_directory("vbi_ros"), "config")


def generate_launch_description():
    sim_time = {"use_sim_time": True}
    return LaunchDescription([
        DeclareLaunchArgument("bag"),
        DeclareLaunchArgument("rate", default_value="1.0"),
        DeclareLaunchArgument("record", default_value="false"),
        DeclareLaunchArgument("namespace", default_value=""),
        Node(package="vbi_ros", executable="replay", name="replay", namespace=LaunchConfiguration("namespace"),
             parameters=[os.path.join(CONFIG, "replay.yaml"),
                         {"bag": LaunchConfiguration("bag"), "rate": LaunchConfiguration("rate"),
                          # the recorded prediction is not replayed: the predictor makes a new one
                          "exclude_topics": ["/rig/prediction", "/rig/speed_estimate", "/rig/run_events"]}],
             output="screen"),
        Node(package="vbi_ros", executable="predictor", name="predictor", namespace=LaunchConfiguration("namespace"),
             parameters=[os.path.join(CONFIG, "predictor.yaml"), sim_time], output="screen"),
        Node(package="vbi_ros", executable="recorder", name="recorder", namespace=LaunchConfiguration("namespace"),
             parameters=[os.path.join(CONFIG, "recorder.yaml"), sim_time], output="screen",
             condition=IfCondition(LaunchConfiguration("record"))),
    ])
