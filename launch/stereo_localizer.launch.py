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

sys.path.insert(0, str(Path(__file__).resolve().parent))  # autotight_launch_common.py
from autotight_launch_common import map_description, single_node_launch

#: launch argument -> the node's topic (and the argument's default)
TOPICS = {"keypoints": "keypoints"}


def generate_launch_description():
    return single_node_launch(
        "stereo_localizer",
        namespace="stereo",
        params_file="stereo_localizer.yaml",
        map_description=map_description("landmark", "landmarks"),
        topics=TOPICS,
        describe=lambda name: (
            "PointCloud2 keypoint input topic (id, u_l, v_l, u_r, v_r; relative to "
            "<namespace>, or absolute)"
        ),
    )
