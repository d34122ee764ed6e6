"""range_localizer alone, namespaced, with the shipped params file.

ros2 launch autotight_ros range_localizer.launch.py namespace:=uwb params_file:=/path/my_uwb.yaml
(a copy of the shipped file with anchor_id_pattern and frames set) map_file:=/path/anchors.yaml
The node runs in /<namespace> and subscribes <ranges> (default ``ranges``, relative to
<namespace>); outputs /<namespace>/pose, certificate, odometry, path, map_markers. Without
map_file it takes the anchors from its map topic (``anchors``).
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
            executable="range_localizer",
            name="range_localizer",
            namespace=LaunchConfiguration("namespace"),
            output="screen",
            parameters=[LaunchConfiguration("params_file"), overrides],
            remappings=[("ranges", LaunchConfiguration("ranges"))],
            ros_arguments=log_arguments(),
        )
    ]


def generate_launch_description():
    return LaunchDescription(
        [
            *common_arguments(
                namespace="uwb",
                namespace_description="namespace of the node and its topics",
                params_default=shipped_params("range_localizer.yaml"),
                params_description="parameters of range_localizer (the shipped file by default)",
                map_description=map_description("anchor", "anchors"),
            ),
            DeclareLaunchArgument(
                "ranges",
                default_value="ranges",
                description="sensor_msgs/Range input topic (relative to <namespace>, or absolute)",
            ),
            OpaqueFunction(function=_nodes),
        ]
    )
