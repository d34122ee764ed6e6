"""UWB pipeline: a UWB driver's sensor_msgs/Range stream -> range_localizer -> position + tf.

ros2 launch autotight_ros uwb_pipeline.launch.py ranges:=/uwb/ranges map_file:=/path/anchors.yaml \
    params_file:=/path/my_uwb.yaml   # anchor_id_pattern, frames set there
Runs in <namespace> (default ``uwb``): outputs /uwb/pose, certificate, odometry, path, map_markers.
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
        DeclareLaunchArgument("ranges", default_value="/uwb/ranges"),
        DeclareLaunchArgument("map_file"),
        DeclareLaunchArgument("params_file", default_value=PathJoinSubstitution(
            CONFIG + ["range_localizer.yaml"])),
        Node(package="autotight_ros", executable="range_localizer", name="range_localizer",
             namespace=LaunchConfiguration("namespace"), output="screen",
             parameters=[LaunchConfiguration("params_file"),
                         {"map_file": LaunchConfiguration("map_file")}],
             remappings=[("ranges", LaunchConfiguration("ranges"))]),
    ])
