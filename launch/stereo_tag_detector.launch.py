"""stereo_tag_detector alone, namespaced, with the shipped params file.

ros2 launch autotight_ros stereo_tag_detector.launch.py namespace:=stereo \
    left_image:=/cam/left/image_rect right_image:=/cam/right/image_rect
Inputs: the rectified images (+ camera_info), relative to <namespace> by default
(``left/image_rect`` ...) or absolute; output /<namespace>/keypoints. The detector has no map:
``map_file`` is accepted for a uniform command line and must stay empty.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # autotight_launch_common.py
from autotight_launch_common import single_node_launch

#: launch argument -> the node's topic (and the argument's default)
TOPICS = {
    "left_image": "left/image_rect",
    "right_image": "right/image_rect",
    "left_camera_info": "left/camera_info",
    "right_camera_info": "right/camera_info",
}


def generate_launch_description():
    return single_node_launch(
        "stereo_tag_detector",
        namespace="stereo",
        params_file="stereo_tag_detector.yaml",
        map_description="must stay empty: the detector takes no map (uniform command line "
        "with the localizer files)",
        topics=TOPICS,
        describe=lambda name: (
            f"{name.replace('_', ' ')} topic (relative to <namespace>, or absolute)"
        ),
        takes_map=False,
    )
