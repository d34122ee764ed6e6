"""Stereo pipeline: rectified stereo images -> stereo_tag_detector -> stereo_localizer -> pose + tf.

ros2 launch autotight_ros stereo_pipeline.launch.py map_file:=/path/tags.yaml \
    left_image:=/cam/left/image_rect right_image:=/cam/right/image_rect \
    left_camera_info:=/cam/left/camera_info right_camera_info:=/cam/right/camera_info \
    localizer_params_file:=/path/my_stereo.yaml   # frames (base_frame, base_T_camera) set there
Both nodes run in <namespace> (default ``stereo``) and meet on <namespace>/keypoints; the localizer
reads the intrinsics from the camera's CameraInfo topics. The map's ids must match the detector's
(tag ids, or 4*tag+k with ``corners: true`` in the detector params file).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

CONFIG = [FindPackageShare("autotight_ros"), "config"]


def generate_launch_description():
    namespace = LaunchConfiguration("namespace")
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="stereo"),
        DeclareLaunchArgument("left_image", default_value="/camera/left/image_rect"),
        DeclareLaunchArgument("right_image", default_value="/camera/right/image_rect"),
        DeclareLaunchArgument("left_camera_info", default_value="/camera/left/camera_info"),
        DeclareLaunchArgument("right_camera_info", default_value="/camera/right/camera_info"),
        DeclareLaunchArgument("map_file"),
        DeclareLaunchArgument("detector_params_file", default_value=PathJoinSubstitution(
            CONFIG + ["stereo_tag_detector.yaml"])),
        DeclareLaunchArgument("localizer_params_file", default_value=PathJoinSubstitution(
            CONFIG + ["stereo_localizer.yaml"])),
        Node(package="autotight_ros", executable="stereo_tag_detector",
             name="stereo_tag_detector", namespace=namespace, output="screen",
             parameters=[LaunchConfiguration("detector_params_file")],
             remappings=[("left/image_rect", LaunchConfiguration("left_image")),
                         ("right/image_rect", LaunchConfiguration("right_image")),
                         ("left/camera_info", LaunchConfiguration("left_camera_info")),
                         ("right/camera_info", LaunchConfiguration("right_camera_info"))]),
        Node(package="autotight_ros", executable="stereo_localizer", name="stereo_localizer",
             namespace=namespace, output="screen",
             parameters=[LaunchConfiguration("localizer_params_file"),
                         {"map_file": LaunchConfiguration("map_file"),
                          "camera_info_left_topic": LaunchConfiguration("left_camera_info"),
                          "camera_info_right_topic": LaunchConfiguration("right_camera_info")}]),
    ])
