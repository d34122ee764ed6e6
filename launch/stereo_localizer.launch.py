"""stereo_localizer alone, namespaced, with the shipped params file.

ros2 launch autotight_ros stereo_localizer.launch.py namespace:=stereo \
    params_file:=/path/my_stereo.yaml map_file:=/path/tags.yaml
(a copy of the shipped file with frames and intrinsics or camera_info topics set)
The node runs in /<namespace> and subscribes <keypoints> (default ``keypoints``, relative to
<namespace>); outputs /<namespace>/pose, certificate, odometry, path, map_markers. Without
map_file it takes the landmarks from its map topic (``landmarks``).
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
    runtime_overrides,
    shipped_params,
)


def _nodes(context):
    overrides = runtime_overrides(context)
    return [
        Node(
            package="autotight_ros",
            executable="stereo_localizer",
            name="stereo_localizer",
            namespace=LaunchConfiguration("namespace"),
            output="screen",
            parameters=[LaunchConfiguration("params_file"), overrides],
            remappings=[("keypoints", LaunchConfiguration("keypoints"))],
            ros_arguments=log_arguments(),
        )
    ]


def generate_launch_description():
    return LaunchDescription(
        [
            *common_arguments(
                namespace="stereo",
                namespace_description="namespace of the node and its topics",
                params_default=shipped_params("stereo_localizer.yaml"),
                params_description="parameters of stereo_localizer (the shipped file by default)",
                map_description=map_description("landmark", "landmarks"),
            ),
            DeclareLaunchArgument(
                "keypoints",
                default_value="keypoints",
                description="PointCloud2 keypoint input topic (id, u_l, v_l, u_r, "
                "v_r; relative to <namespace>, or absolute)",
            ),
            OpaqueFunction(function=_nodes),
        ]
    )
