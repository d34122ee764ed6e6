"""Launch arguments and name rules shared by the launch files of autotight_ros (no launch file).

Each ``*.launch.py`` loads this module from its own directory (``launch/`` of the source tree, or
``share/autotight_ros/launch`` of a colcon install, where setup.py installs it next to them), so
it imports only launch and launch_ros and the package's Python layers never import launch.

Rules every file follows: the five arguments of :func:`common_arguments` (``namespace``,
``params_file``, ``map_file``, ``use_sim_time``, ``log_level``), each with a description; topic
arguments relative to the robot namespace unless they start with ``/``; an empty ``map_file``
keeps the params file's ``map_file`` (else the node takes the map from its latched map topic).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.launch_context import LaunchContext
from launch.launch_description import LaunchDescription
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

PACKAGE = "autotight_ros"
#: what ``--ros-args --log-level`` accepts (rcutils severities)
LOG_LEVELS = ("debug", "info", "warn", "error", "fatal")
BOOLEANS = ("true", "false")


def shipped_params(name: str) -> PathJoinSubstitution:
    """``<share>/autotight_ros/config/<name>``: a parameters file the package installs."""
    return PathJoinSubstitution([FindPackageShare(PACKAGE), "config", name])


def common_arguments(
    *,
    namespace: str,
    namespace_description: str,
    params_default: Any,
    params_description: str,
    map_description: str,
    nodes: str = "node",
) -> list[DeclareLaunchArgument]:
    """``namespace``, ``params_file``, ``map_file``, ``use_sim_time`` and ``log_level``, described
    (``nodes``: "node" or "both nodes", the subject of the last two descriptions)."""
    clocks = "clock" if nodes == "node" else "clocks"
    return [
        DeclareLaunchArgument(
            "namespace", default_value=namespace, description=namespace_description
        ),
        DeclareLaunchArgument(
            "params_file", default_value=params_default, description=params_description
        ),
        DeclareLaunchArgument("map_file", default_value="", description=map_description),
        DeclareLaunchArgument(
            "use_sim_time",
            default_value="false",
            choices=list(BOOLEANS),
            description=f"true: {nodes} {clocks} from /clock (ros2 bag play --clock)",
        ),
        DeclareLaunchArgument(
            "log_level",
            default_value="info",
            choices=list(LOG_LEVELS),
            description=f"log level of the {nodes}: " + ", ".join(LOG_LEVELS),
        ),
    ]


def map_description(kind: str, topic: str) -> str:
    """Description of ``map_file`` for a map of ``kind`` (tag, landmark, anchor) on ``topic``."""
    return (
        f"YAML {kind} map ({{id, xyz}}); empty: the params file's map_file, else the map "
        f"topic (map_topic, default '{topic}')"
    )


def topic_arguments(defaults: dict[str, str], describe) -> list[DeclareLaunchArgument]:
    """One argument per topic (name -> default), described by ``describe(name)``."""
    return [
        DeclareLaunchArgument(name, default_value=topic, description=describe(name))
        for name, topic in defaults.items()
    ]


def resolve_topic(context: LaunchContext, name: str) -> str:
    """Topic argument ``name`` resolved against ``namespace`` (kept when absolute)."""
    value = LaunchConfiguration(name).perform(context)
    if value.startswith("/"):
        return value
    namespace = LaunchConfiguration("namespace").perform(context).strip("/")
    return "/" + "/".join(p for p in (namespace, value) if p)


def nested_namespace(context: LaunchContext) -> str:
    """``/<namespace>/<node_namespace>`` without empty parts (the pipelines' node namespace)."""
    parts = (
        LaunchConfiguration(n).perform(context).strip("/") for n in ("namespace", "node_namespace")
    )
    return "/" + "/".join(p for p in parts if p)


def sim_time_override() -> dict[str, Any]:
    """Inline ``use_sim_time`` parameter of every node (``true``: the clock of /clock)."""
    return {"use_sim_time": LaunchConfiguration("use_sim_time")}


def runtime_overrides(context: LaunchContext) -> dict[str, Any]:
    """Inline parameters of a localizer, applied after its params file: ``use_sim_time`` and,
    when given, ``map_file`` (an empty one keeps the params file's value or the map topic)."""
    overrides = sim_time_override()
    map_file = LaunchConfiguration("map_file").perform(context)
    if map_file:
        overrides["map_file"] = map_file
    return overrides


def log_arguments() -> list[Any]:
    """``--ros-args`` of every node: ``--log-level <log_level>``."""
    return ["--log-level", LaunchConfiguration("log_level")]


def autotight_node(
    executable: str, namespace: Any, parameters: list[Any], remappings: list[Any] | None = None
) -> Node:
    """A node of this package named after its executable, its output on the screen and
    ``--log-level <log_level>``; ``parameters``: the params file first, inline overrides after."""
    return Node(
        package=PACKAGE,
        executable=executable,
        name=executable,
        namespace=namespace,
        output="screen",
        parameters=parameters,
        remappings=remappings or [],
        ros_arguments=log_arguments(),
    )


def single_node_launch(
    executable: str,
    *,
    namespace: str,
    params_file: str,
    map_description: str,
    topics: dict[str, str],
    describe: Callable[[str], str],
    takes_map: bool = True,
) -> LaunchDescription:
    """The launch description of one node alone: the common arguments (``namespace`` default
    ``namespace``, the shipped ``params_file``), one argument per topic (``topics``: argument ->
    the node's own topic name, also the default; relative to ``namespace`` or absolute) and the
    node in ``namespace``. ``takes_map=False`` (the detector): a non-empty ``map_file`` stops
    the launch with the reason."""

    def nodes(context: LaunchContext) -> list[Node]:
        if takes_map:
            overrides = runtime_overrides(context)
        elif LaunchConfiguration("map_file").perform(context):
            raise RuntimeError(
                f"{executable} takes no map: give map_file to stereo_localizer "
                "(stereo_localizer.launch.py or stereo_pipeline.launch.py)"
            )
        else:
            overrides = sim_time_override()
        remaps = [(topic, LaunchConfiguration(arg)) for arg, topic in topics.items()]
        return [
            autotight_node(
                executable,
                LaunchConfiguration("namespace"),
                [LaunchConfiguration("params_file"), overrides],
                remaps,
            )
        ]

    return LaunchDescription(
        [
            *common_arguments(
                namespace=namespace,
                namespace_description="namespace of the node and its topics",
                params_default=shipped_params(params_file),
                params_description=f"parameters of {executable} (the shipped file by default)",
                map_description=map_description,
            ),
            *topic_arguments(topics, describe),
            OpaqueFunction(function=nodes),
        ]
    )
