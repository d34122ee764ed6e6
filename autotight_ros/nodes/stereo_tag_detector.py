"""``stereo_tag_detector``: rectified stereo images -> AprilTag keypoint cloud for ``stereo_localizer``.

Subscribes ``left/image_rect`` and ``right/image_rect`` (``sensor_msgs/Image`` mono8 / bgr8 / rgb8,
rectified) and, optionally, ``left/camera_info`` / ``right/camera_info`` (used to check the image
size); pairs left and right by exact stamp (each side keeps at most ``pair_buffer`` unpaired
images; older ones are dropped and counted); detects AprilTags with OpenCV's aruco module
(``family``; near last frame's tags, the right image on the left tags' rows, see
``autotight_ros.vision.tag_tracker``) and publishes ``keypoints`` (PointCloud2 ``id, u_l, v_l, u_r, v_r``, the layout of
``msg_adapters.keypoints``) with the image stamp and the left image's frame id: one point per tag
centre (id = tag id) or, with ``corners``, four per tag (id = 4 * tag + k, see
``autotight_ros.vision.apriltags``). The landmark map of the localizer must use the same ids.
No exception leaves a callback: a bad image is logged, counted and skipped.
"""

from __future__ import annotations

import sys
import time
from collections import Counter, OrderedDict
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_msgs.msg import Header

from autotight_ros.vision.apriltags import FAMILIES, stereo_keypoints
from autotight_ros.vision.tag_tracker import StereoTagTracker, TrackerConfig
from msg_adapters.camera_info import camera_info_problem
from msg_adapters.errors import AdapterError
from msg_adapters.images import gray_from_image
from msg_adapters.keypoints import cloud_from_keypoints
from msg_adapters.stamps import stamp_to_ns

from .entry import run_node
from .guard import REPORT_PERIOD_S, CallbackGuard, short
from .params import Param, declare_params, positive
from .qos import output_qos, sensor_input_qos

NODE_NAME = "stereo_tag_detector"
DETECTOR_PARAMS = [
    Param(
        "family",
        "36h11",
        "AprilTag family (OpenCV aruco dictionary)",
        choices=tuple(sorted(FAMILIES)),
    ),
    Param("corners", False, "publish the four tag corners (ids 4*tag+k) instead of the centre"),
    positive(
        "max_row_diff_px",
        2.0,
        "largest left/right row difference of an associated tag point in the rectified pair [px]",
        at_least=1e-3,
        at_most=1e3,
    ),
    Param(
        "roi_tracking",
        True,
        "search near last frame's tags (whole image every full_frame_period frames and when a "
        "tag is lost) and the right image on the left tags' rows; false: both images whole",
    ),
    Param(
        "full_frame_period",
        10,
        "with roi_tracking: search the whole left image every this many pairs (new tags)",
        at_least=1,
        at_most=100_000,
    ),
    Param(
        "roi_margin_px",
        40.0,
        "with roi_tracking: margin around a tag's last box [px] (at least half its side)",
        at_least=0.0,
        at_most=10_000.0,
    ),
    Param(
        "decimate",
        1,
        "find tags on the image shrunk by this factor, corners refined at full resolution "
        "(faster; misses tags below about decimate x 30 px)",
        at_least=1,
        at_most=4,
    ),
    Param(
        "threshold_window_px",
        13,
        "adaptive threshold window [px, odd, at the detection scale]; 0: OpenCV's sweep 3, 13, 23",
        check=lambda v: (
            None if v == 0 or (v >= 3 and v % 2 == 1) else "must be 0 or an odd number >= 3"
        ),
        at_least=0,
        at_most=255,
    ),
    positive(
        "small_tag_px",
        32.0,
        "whole-image searches and boxes holding a tag of side below this [px] add the 3 px "
        "threshold window (small tags)",
        at_most=10_000.0,
    ),
    Param(
        "pair_buffer",
        5,
        "unpaired images kept per side while waiting for the other side",
        at_least=1,
        at_most=1000,
    ),
    Param(
        "qos_depth",
        5,
        "depth of the image and keypoint queues (keep last)",
        at_least=1,
        at_most=10_000,
    ),
]
SIDES = ("left", "right")


class StereoTagDetectorNode(Node):
    """Stereo image pairs -> keypoint clouds (never raises from a callback)."""

    def __init__(self, node_name: str = NODE_NAME, **node_kwargs: Any) -> None:
        super().__init__(node_name, **node_kwargs)
        self.counters: Counter = Counter()
        self.last_detection_ms: float | None = None
        self._images: dict[str, OrderedDict] = {side: OrderedDict() for side in SIDES}
        self._sizes: dict[str, tuple[int, int]] = {}
        self._last_report: dict[str, float] = {}
        self._guard = CallbackGuard(self.get_logger(), self.counters, self._report)
        try:
            self.params = declare_params(self, DETECTOR_PARAMS)
            self._tracker = StereoTagTracker(
                self.params["family"],
                TrackerConfig(
                    roi_tracking=self.params["roi_tracking"],
                    full_frame_period=self.params["full_frame_period"],
                    roi_margin_px=self.params["roi_margin_px"],
                    decimate=self.params["decimate"],
                    threshold_window_px=self.params["threshold_window_px"],
                    small_tag_px=self.params["small_tag_px"],
                ),
            )
            depth = self.params["qos_depth"]
            self.keypoints_pub = self.create_publisher(PointCloud2, "keypoints", output_qos(depth))
            self.diagnostics_pub = self.create_publisher(
                DiagnosticArray, "diagnostics", output_qos(depth)
            )
            for side in SIDES:
                self.create_subscription(
                    Image,
                    f"{side}/image_rect",
                    self._guarded(f"{side} image", lambda m, s=side: self._on_image(s, m)),
                    sensor_input_qos(depth),
                )
                self.create_subscription(
                    CameraInfo,
                    f"{side}/camera_info",
                    self._guarded(f"{side} camera info", lambda m, s=side: self._on_info(s, m)),
                    sensor_input_qos(depth),
                )
        except Exception:
            self.destroy_node()
            raise
        self.get_logger().info(
            f"ready: AprilTag {self.params['family']}, "
            f"{'corners' if self.params['corners'] else 'centres'}"
        )

    def _guarded(self, what: str, callback):
        """Fail-closed callback (guard.py): counted (``errors`` and ``callback_errors``), logged
        and reported on ``diagnostics`` at most once per second each."""
        return self._guard.wrap(what, callback)

    def _report(self, what: str, msg: Any, err: BaseException) -> None:
        self.counters["errors"] += 1
        self.report_problem(
            what,
            short(f"{what} callback failed: {type(err).__name__}: {err}"),
            DiagnosticStatus.ERROR,
        )

    def report_problem(self, what: str, text: str, level=DiagnosticStatus.WARN) -> None:
        """A DiagnosticArray on ``diagnostics`` (message ``text``, the counters as values) at most
        once per REPORT_PERIOD_S per ``what``."""
        now = time.monotonic()
        if now - self._last_report.get(what, -REPORT_PERIOD_S) < REPORT_PERIOD_S:
            return
        self._last_report[what] = now
        status = DiagnosticStatus(
            level=level,
            name=self.get_fully_qualified_name(),
            message=short(text),
            values=[KeyValue(key=k, value=str(v)) for k, v in sorted(self.counters.items())],
        )
        self.diagnostics_pub.publish(
            DiagnosticArray(header=Header(stamp=self.get_clock().now().to_msg()), status=[status])
        )

    def _on_info(self, side: str, msg: CameraInfo) -> None:
        """Image size of the latest valid CameraInfo; an invalid one (0x0, NaN, uncalibrated)
        is reported and not latched, so it cannot block the images."""
        problem = camera_info_problem(msg, need_size=True)
        if problem:
            self.counters["rejected_camera_info"] += 1
            self.get_logger().warning(
                f"{side} CameraInfo rejected: {problem}", throttle_duration_sec=1.0
            )
            self.report_problem("camera info", f"{side} CameraInfo rejected: {problem}")
            return
        self._sizes[side] = (int(msg.width), int(msg.height))

    def _on_image(self, side: str, msg: Image) -> None:
        size = self._sizes.get(side)
        if size is not None and size != (msg.width, msg.height):
            self.counters["size_mismatch"] += 1
            self.get_logger().warning(
                f"{side} image is {msg.width}x{msg.height} but its "
                f"CameraInfo says {size[0]}x{size[1]}; skipped",
                throttle_duration_sec=1.0,
            )
            self.report_problem(
                "image size",
                f"{side} image is {msg.width}x{msg.height} but "
                f"its CameraInfo says {size[0]}x{size[1]}; skipped",
            )
            return
        stamp = stamp_to_ns(msg.header.stamp)
        other = self._images["right" if side == "left" else "left"]
        partner = other.pop(stamp, None)
        if partner is None:
            buffer = self._images[side]
            buffer[stamp] = msg
            while len(buffer) > self.params["pair_buffer"]:
                buffer.popitem(last=False)
                self.counters["unpaired_dropped"] += 1
            return
        left, right = (msg, partner) if side == "left" else (partner, msg)
        for buffer in self._images.values():  # older unpaired images can no longer be paired
            for old in [s for s in buffer if s < stamp]:
                del buffer[old]
                self.counters["unpaired_dropped"] += 1
        self.process_pair(left, right)

    def process_pair(self, left: Image, right: Image) -> PointCloud2 | None:
        """Detect, associate and publish the keypoints of one stereo pair (None: bad image)."""
        start = time.perf_counter()
        try:
            gray_l, gray_r = gray_from_image(left), gray_from_image(right)
        except AdapterError as err:
            self.counters["bad_images"] += 1
            self.get_logger().warning(f"image pair skipped: {err}", throttle_duration_sec=1.0)
            self.report_problem("image", f"image pair skipped: {err}")
            return None
        found_l, found_r = self._tracker.detect_pair(gray_l, gray_r)
        tags = stereo_keypoints(
            found_l,
            found_r,
            corners=self.params["corners"],
            max_row_diff_px=self.params["max_row_diff_px"],
        )
        self.counters["pairs"] += 1
        self.counters["tags_one_side_only"] += tags.left_only + tags.right_only
        self.counters["tags_off_epipolar"] += tags.off_epipolar
        self.counters.update(self._tracker.take_counters())
        cloud = cloud_from_keypoints(
            tags.ids, tags.pixels, stamp=left.header.stamp, frame_id=left.header.frame_id
        )
        self.keypoints_pub.publish(cloud)
        self.last_detection_ms = (time.perf_counter() - start) * 1e3
        self.get_logger().debug(f"{len(tags.ids)} keypoints in {self.last_detection_ms:.1f} ms")
        return cloud


def main(args: list[str] | None = None) -> int:
    """Console entry point ``stereo_tag_detector`` (``ros2 run autotight_ros stereo_tag_detector``)."""
    return run_node(
        StereoTagDetectorNode,
        NODE_NAME,
        args,
        DETECTOR_PARAMS,
        "Rectified stereo images -> AprilTag keypoint cloud for stereo_localizer.",
    )


if __name__ == "__main__":
    sys.exit(main())
