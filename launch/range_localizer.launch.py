"""range_localizer alone, namespaced, with the shipped params file.

ros2 launch autotight_ros range_localizer.launch.py namespace:=uwb params_file:=/path/my_uwb.yaml
(a copy of the shipped file with anchor_id_pattern and frames set) map_file:=/path/anchors.yaml
The node runs in /<namespace> and subscribes <ranges> (default ``ranges``, relative to
<namespace>); outputs /<namespace>/pose, certificate, odometry, path, map_markers. Without
map_file it takes the anchors from its map topic (``anchors``).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # autotight_launch_common.py
from autotight_launch_common import map_description, single_node_launch

#: launch argument -> the node's topic (and the argument's default)
TOPICS = {"ranges": "ranges"}


def generate_launch_description():
    return single_node_launch(
        "range_localizer",
        namespace="uwb",
        params_file="range_localizer.yaml",
        map_description=map_description("anchor", "anchors"),
        topics=TOPICS,
        describe=lambda name: (
            "sensor_msgs/Range input topic (relative to <namespace>, or absolute)"
        ),
    )
