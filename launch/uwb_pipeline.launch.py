"""UWB pipeline: a UWB driver's sensor_msgs/Range stream -> range_localizer -> position + tf.

ros2 launch autotight_ros uwb_pipeline.launch.py namespace:=robot1 map_file:=/path/anchors.yaml \
    params_file:=/path/my_uwb.yaml   # anchor_id_pattern, frames set there
The node runs in /<namespace>/<node_namespace> (default /uwb): it subscribes <ranges> (default
``uwb/ranges``, relative to <namespace>: /robot1/uwb/ranges) and publishes pose, certificate,
odometry, path, map_markers there. Without map_file it takes the anchors from its map topic
(``anchors``, a latched PointCloud2). ``ros2 launch ... --show-args`` describes every argument.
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
)


def _nodes(context):
    overrides = runtime_overrides(context)
    return [
        Node(
            package="autotight_ros",
            executable="range_localizer",
            name="range_localizer",
            namespace=nested_namespace(context),
            output="screen",
            parameters=[LaunchConfiguration("params_file"), overrides],
            remappings=[("ranges", resolve_topic(context, "ranges"))],
            ros_arguments=log_arguments(),
        )
    ]


def generate_launch_description():
    return LaunchDescription(
        [
            *common_arguments(
                namespace="",
                namespace_description="robot namespace: the node runs in "
                "/<namespace>/<node_namespace>; relative topic arguments resolve "
                "in /<namespace>",
                params_default=shipped_params("range_localizer.yaml"),
                params_description="parameters of range_localizer (the shipped file by default)",
                map_description=map_description("anchor", "anchors"),
            ),
            DeclareLaunchArgument(
                "node_namespace",
                default_value="uwb",
                description="namespace of the node (and of its outputs) inside <namespace>",
            ),
            DeclareLaunchArgument(
                "ranges",
                default_value="uwb/ranges",
                description="sensor_msgs/Range input topic of the UWB driver "
                "(relative to <namespace>, or absolute)",
            ),
            OpaqueFunction(function=_nodes),
        ]
    )
