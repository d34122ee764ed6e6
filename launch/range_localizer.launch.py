"""range_localizer alone, namespaced, with the shipped params file.

ros2 launch autotight_ros range_localizer.launch.py namespace:=uwb params_file:=/path/my_uwb.yaml
(a copy of the shipped file with map_file, anchor_id_pattern and frames set)
Outputs: /<namespace>/pose, certificate, odometry, path, map_markers (distinct from stereo_localizer's).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

CONFIG = [FindPackageShare("autotight_ros"), "config"]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="uwb"),
        DeclareLaunchArgument("params_file", default_value=PathJoinSubstitution(
            CONFIG + ["range_localizer.yaml"])),
        DeclareLaunchArgument("ranges", default_value="ranges"),
        Node(package="autotight_ros", executable="range_localizer", name="range_localizer",
             namespace=LaunchConfiguration("namespace"), output="screen",
             parameters=[LaunchConfiguration("params_file")],
             remappings=[("ranges", LaunchConfiguration("ranges"))]),
    ])
