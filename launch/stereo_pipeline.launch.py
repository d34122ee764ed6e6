"""Stereo pipeline: rectified stereo images -> stereo_tag_detector -> stereo_localizer -> pose + tf.

ros2 launch autotight_ros stereo_pipeline.launch.py namespace:=robot1 map_file:=/path/tags.yaml \
    localizer_params_file:=/path/my_stereo.yaml   # frames (base_frame, ...) set there
Both nodes run in /<namespace>/<node_namespace> (default /stereo) and meet on its ``keypoints``.
The image and camera_info arguments are relative to <namespace> (default
``camera/left/image_rect`` ...: /robot1/camera/left/image_rect), or absolute. The localizer reads
the intrinsics from the CameraInfo topics. Without map_file it takes the tags from its map topic
(``landmarks``). The map's ids must match the detector's (tag ids, or 4*tag+k with
``corners: true`` in the detector params file). Rectified images: stereo_image_proc (docs/robot.md).
"""

import sys
from pathlib import Path

from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription

sys.path.insert(0, str(Path(__file__).resolve().parent))  # autotight_launch_common.py
from autotight_launch_common import (
    common_arguments,
    log_arguments,
    map_description,
    nested_namespace,
    resolve_topic,
    runtime_overrides,
    shipped_params,
    sim_time_override,
    topic_arguments,
)

CAMERA_TOPICS = {
    "left_image": "camera/left/image_rect",
    "right_image": "camera/right/image_rect",
    "left_camera_info": "camera/left/camera_info",
    "right_camera_info": "camera/right/camera_info",
}


def _camera_doc(name: str) -> str:
    kind = "rectified sensor_msgs/Image" if "image" in name else "sensor_msgs/CameraInfo"
    side = name.split("_")[0]
    return f"{kind} topic of the {side} camera (relative to <namespace>, or absolute)"


def _nodes(context):
    namespace = nested_namespace(context)
    extra = LaunchConfiguration("params_file").perform(context)
    common = sim_time_override()
    localizer = {
        "camera_info_left_topic": resolve_topic(context, "left_camera_info"),
        "camera_info_right_topic": resolve_topic(context, "right_camera_info"),
        **runtime_overrides(context),
    }
    return [
        Node(
            package="autotight_ros",
            executable="stereo_tag_detector",
            name="stereo_tag_detector",
            namespace=namespace,
            output="screen",
            parameters=[LaunchConfiguration("detector_params_file"), common]
            + ([extra] if extra else []),
            remappings=[
                ("left/image_rect", resolve_topic(context, "left_image")),
                ("right/image_rect", resolve_topic(context, "right_image")),
                ("left/camera_info", resolve_topic(context, "left_camera_info")),
                ("right/camera_info", resolve_topic(context, "right_camera_info")),
            ],
            ros_arguments=log_arguments(),
        ),
        Node(
            package="autotight_ros",
            executable="stereo_localizer",
            name="stereo_localizer",
            namespace=namespace,
            output="screen",
            parameters=[LaunchConfiguration("localizer_params_file"), localizer]
            + ([extra] if extra else []),
            ros_arguments=log_arguments(),
        ),
    ]


def generate_launch_description():
    return LaunchDescription(
        [
            *common_arguments(
                namespace="",
                namespace_description="robot namespace: the nodes run in "
                "/<namespace>/<node_namespace>; relative topic arguments resolve "
                "in /<namespace>",
                params_default="",
                params_description="optional extra parameters file applied to both nodes "
                "after their own (key sections by node name: stereo_tag_detector:, "
                "stereo_localizer:); empty: none",
                map_description=map_description("tag", "landmarks"),
                nodes="both nodes",
            ),
            DeclareLaunchArgument(
                "node_namespace",
                default_value="stereo",
                description="namespace of both nodes (and their outputs) inside <namespace>",
            ),
            *topic_arguments(CAMERA_TOPICS, _camera_doc),
            DeclareLaunchArgument(
                "detector_params_file",
                default_value=shipped_params("stereo_tag_detector.yaml"),
                description="parameters of stereo_tag_detector (the shipped file by default)",
            ),
            DeclareLaunchArgument(
                "localizer_params_file",
                default_value=shipped_params("stereo_localizer.yaml"),
                description="parameters of stereo_localizer (the shipped file by default)",
            ),
            OpaqueFunction(function=_nodes),
        ]
    )
