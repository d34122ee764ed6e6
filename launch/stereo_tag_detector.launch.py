"""stereo_tag_detector alone, namespaced, with the shipped params file.

ros2 launch autotight_ros stereo_tag_detector.launch.py left_image:=/cam/left/image_rect \
    right_image:=/cam/right/image_rect
Inputs: the rectified images (+ camera_info); output /<namespace>/keypoints.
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
            CONFIG + ["stereo_tag_detector.yaml"])),
        DeclareLaunchArgument("left_image", default_value="/camera/left/image_rect"),
        DeclareLaunchArgument("right_image", default_value="/camera/right/image_rect"),
        DeclareLaunchArgument("left_camera_info", default_value="/camera/left/camera_info"),
        DeclareLaunchArgument("right_camera_info", default_value="/camera/right/camera_info"),
        Node(package="autotight_ros", executable="stereo_tag_detector",
             name="stereo_tag_detector", namespace=LaunchConfiguration("namespace"),
             output="screen", parameters=[LaunchConfiguration("params_file")],
             remappings=[("left/image_rect", LaunchConfiguration("left_image")),
                         ("right/image_rect", LaunchConfiguration("right_image")),
                         ("left/camera_info", LaunchConfiguration("left_camera_info")),
                         ("right/camera_info", LaunchConfiguration("right_camera_info"))]),
    ])
