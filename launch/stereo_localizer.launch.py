"""stereo_localizer alone, namespaced, with the shipped params file.

ros2 launch autotight_ros stereo_localizer.launch.py namespace:=stereo params_file:=/path/my_stereo.yaml
(a copy of the shipped file with map_file, frames and intrinsics set)
Outputs: /<namespace>/pose, certificate, odometry, path, map_markers (distinct from range_localizer's).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

CONFIG = [FindPackageShare("autotight_ros"), "config"]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="stereo"),
        DeclareLaunchArgument("params_file", default_value=PathJoinSubstitution(
            CONFIG + ["stereo_localizer.yaml"])),
        DeclareLaunchArgument("keypoints", default_value="keypoints"),
        Node(package="autotight_ros", executable="stereo_localizer", name="stereo_localizer",
             namespace=LaunchConfiguration("namespace"), output="screen",
             parameters=[LaunchConfiguration("params_file")],
             remappings=[("keypoints", LaunchConfiguration("keypoints"))]),
    ])
