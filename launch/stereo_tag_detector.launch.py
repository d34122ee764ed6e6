"""stereo_tag_detector alone, namespaced, with the shipped params file.

ros2 launch autotight_ros stereo_tag_detector.launch.py namespace:=stereo \
    left_image:=/cam/left/image_rect right_image:=/cam/right/image_rect
Inputs: the rectified images (+ camera_info), relative to <namespace> by default
(``left/image_rect`` ...) or absolute; output /<namespace>/keypoints. The detector has no map:
``map_file`` is accepted for a uniform command line and must stay empty.
"""

import sys
from pathlib import Path

from launch.actions import OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription

sys.path.insert(0, str(Path(__file__).resolve().parent))  # autotight_launch_common.py
from autotight_launch_common import (
    common_arguments,
    log_arguments,
    shipped_params,
    sim_time_override,
    topic_arguments,
)

TOPICS = {
    "left_image": "left/image_rect",
    "right_image": "right/image_rect",
    "left_camera_info": "left/camera_info",
    "right_camera_info": "right/camera_info",
}


def _nodes(context):
    if LaunchConfiguration("map_file").perform(context):
        raise RuntimeError(
            "stereo_tag_detector takes no map: give map_file to stereo_localizer "
            "(stereo_localizer.launch.py or stereo_pipeline.launch.py)"
        )
    overrides = sim_time_override()
    return [
        Node(
            package="autotight_ros",
            executable="stereo_tag_detector",
            name="stereo_tag_detector",
            namespace=LaunchConfiguration("namespace"),
            output="screen",
            parameters=[LaunchConfiguration("params_file"), overrides],
            remappings=[
                ("left/image_rect", LaunchConfiguration("left_image")),
                ("right/image_rect", LaunchConfiguration("right_image")),
                ("left/camera_info", LaunchConfiguration("left_camera_info")),
                ("right/camera_info", LaunchConfiguration("right_camera_info")),
            ],
            ros_arguments=log_arguments(),
        )
    ]


def generate_launch_description():
    return LaunchDescription(
        [
            *common_arguments(
                namespace="stereo",
                namespace_description="namespace of the node and its topics",
                params_default=shipped_params("stereo_tag_detector.yaml"),
                params_description="parameters of stereo_tag_detector (the shipped file by "
                "default)",
                map_description="must stay empty: the detector takes no map (uniform "
                "command line with the localizer files)",
            ),
            *topic_arguments(
                TOPICS,
                lambda name: (
                    f"{name.replace('_', ' ')} topic (relative to <namespace>, or absolute)"
                ),
            ),
            OpaqueFunction(function=_nodes),
        ]
    )
