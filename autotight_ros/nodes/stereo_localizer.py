"""``stereo_localizer``: certified stereo-keypoint pose per frame (matrix-weighted Wahba, paper 001).

Subscribes ``keypoints`` (PointCloud2 ``id, u_l, v_l, u_r, v_r``), the landmark map (``map_file``
or the ``map_topic`` cloud) and optionally left/right ``CameraInfo``; publishes ``pose``
(PoseWithCovarianceStamped) and ``certificate`` (DiagnosticArray), both with the input stamp.
Schedule: a message that arrives while the node is idle is solved at once in the keypoint
callback. Overload (newest input wins): a message that arrived during a solve is only parked, and a
timer (``process_period_s``, armed only while a message is parked) solves the newest parked one
(under the EventsExecutor a task queued behind the waiting messages does it first); a
parked message replaced before it was solved is dropped and counted (``dropped_overload``);
messages lost in the DDS queue are counted from publication sequence gaps (``dropped_queue``, one
publisher assumed).
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, PointCloud2

from autotight_ros.estimators.config import EstimatorConfig
from autotight_ros.estimators.warmup import warm_up_wahba
from autotight_ros.geometry.stereo import intermediate_covariance
from autotight_ros.kernels import BACKEND
from autotight_ros.types import Estimate, InvalidMeasurement, Status, StereoCamera
from msg_adapters.camera_info import camera_info_problem, stereo_camera_from_camera_info
from msg_adapters.errors import AdapterError
from msg_adapters.keypoints import CloudView, cloud_view_from_cdr, keypoints_from_cloud
from msg_adapters.stamps import stamp_to_sec

from .entry import run_node
from .estimator_factory import EstimatorSetupError, make_stereo_localizer
from .executors import runs_tasks_after_queued_events
from .frame_outputs import frame_params
from .localizer_base import LocalizerNode, common_params, steady_clock
from .params import Param, ParameterError, positive
from .qos import latched_map_qos, sensor_input_qos

NODE_NAME = "stereo_localizer"
#: accepted pixel noise std [px]: below, the weights (1/sigma^2) leave the range the SDP is
#: conditioned for; above, no pixel measurement carries information
PIXEL_SIGMA_RANGE = (1e-3, 1e3)
# Defaults: the intrinsics of the starrynight dataset (dataset3.mat), rounded.
STEREO_PARAMS = (
    common_params(map_topic="landmarks", min_measurements=3, qos_depth=5)
    + [
        positive(
            "fu",
            484.5,
            "focal length u [px] (used when no CameraInfo topics are set)",
            at_least=1.0,
            at_most=1e6,
        ),
        positive("fv", 484.5, "focal length v [px]", at_least=1.0, at_most=1e6),
        Param("cu", 321.68, "principal point u [px]", at_least=-1e6, at_most=1e6),
        Param("cv", 247.48, "principal point v [px]", at_least=-1e6, at_most=1e6),
        positive("baseline", 0.24, "stereo baseline [m]", at_least=1e-4, at_most=1e3),
        positive(
            "pixel_sigma_u",
            1.0,
            "pixel noise std, u [px] (paper 001 eq 39-44)",
            at_least=PIXEL_SIGMA_RANGE[0],
            at_most=PIXEL_SIGMA_RANGE[1],
            dynamic=True,
        ),
        positive(
            "pixel_sigma_v",
            1.0,
            "pixel noise std, v [px]",
            at_least=PIXEL_SIGMA_RANGE[0],
            at_most=PIXEL_SIGMA_RANGE[1],
            dynamic=True,
        ),
        Param(
            "pixel_correlation",
            0.0,
            "correlation of left/right pixel noise (u_l, u_r) in the "
            "stereo covariance (geometry/stereo.py intermediate_covariance)",
            check=lambda v: "must lie in (-1, 1)" if not -1.0 < v < 1.0 else None,
        ),
        Param(
            "camera_info_left_topic",
            "",
            "left CameraInfo topic; set with the right one to read "
            "the intrinsics from CameraInfo instead of fu..baseline",
        ),
        Param("camera_info_right_topic", "", "right CameraInfo topic (baseline = -P[3]/P[0])"),
        Param(
            "camera_info_latched",
            False,
            "subscribe CameraInfo transient-local (latched) instead of sensor-data QoS",
        ),
        Param(
            "ransac",
            False,
            "RANSAC front end selects inliers before the certified solve (too "
            "few inliers: no pose); off for data with known association",
        ),
        Param(
            "ransac_method",
            "points3",
            "points3: 3-point absolute orientation on triangulated "
            "points, Mahalanobis chi2 gate (estimators/robust_stereo.py); epnp: cv2.solvePnPRansac",
            choices=("points3", "epnp"),
        ),
        positive(
            "ransac_reprojection_px",
            EstimatorConfig().ransac_reprojection_px,
            "epnp RANSAC inlier threshold on the left image [px]",
            at_least=1e-3,
            at_most=1e4,
            dynamic=True,
        ),
        Param(
            "max_keypoints",
            5000,
            "keypoint clouds with more points are rejected (bounded time and memory per message)",
            at_least=1,
            at_most=1_000_000,
        ),
        positive(
            "process_period_s",
            0.001,
            "delay after which the newest keypoints parked during "
            "a solve are solved (idle arrivals are solved at once; the timer runs only while a "
            "message is parked; under the events executor a task solves it as soon as the "
            "queued messages are taken, the timer is the fallback)",
            at_least=1e-4,
            at_most=3600.0,
        ),
    ]
    + frame_params("camera_frame", "camera_left_optical", extrinsic=True)
)


class StereoLocalizerNode(LocalizerNode):
    """Stereo keypoints + landmark map -> certified pose (never raises from a callback)."""

    SENSOR_FRAME_PARAM = "camera_frame"

    def __init__(self, node_name: str = NODE_NAME, **node_kwargs: Any) -> None:
        self.camera: StereoCamera | None = None
        self._localizer = None
        self._estimator = None
        self._setup_error = ""
        self._pending: PointCloud2 | bytes | None = None  # bytes: raw subscription
        self._idle_since_ns = 0  # wall time [ns] at which the last solve ended
        self._camera_infos: dict[str, CameraInfo] = {}
        super().__init__(node_name, STEREO_PARAMS, **node_kwargs)

    # -- set-up ---------------------------------------------------------------------------------
    def setup(self) -> None:
        p = self.params
        left, right = p["camera_info_left_topic"], p["camera_info_right_topic"]
        if bool(left) != bool(right):
            raise ParameterError(
                "parameters 'camera_info_left_topic' and "
                "'camera_info_right_topic' must be set together"
            )
        if left:
            qos = (
                latched_map_qos() if p["camera_info_latched"] else sensor_input_qos(p["qos_depth"])
            )
            for side, topic in (("left", left), ("right", right)):
                self.create_subscription(
                    CameraInfo,
                    topic,
                    self.guarded(
                        f"{side} camera info",
                        lambda msg, side=side: self._on_camera_info(side, msg),
                    ),
                    qos,
                )
        else:
            self.camera = self._camera_from_params()
        try:  # builds the estimator now: a bad constraint set / templates file refuses the start
            probe = make_stereo_localizer(self.params, self.camera or self._camera_from_params())
        except EstimatorSetupError as err:
            raise ParameterError(str(err)) from err
        self._estimator = probe.estimator
        warm_s = warm_up_wahba(self._estimator)  # compile / load the kernels before the first pose
        self._rebuild()
        # raw: the executor hands over the serialized bytes; only the message that is solved is
        # deserialized, so an input dropped under overload costs a take, not a PointCloud2
        self.create_subscription(
            PointCloud2,
            "keypoints",
            self.guarded_with_info("keypoints", self._on_keypoints),
            sensor_input_qos(p["qos_depth"]),
            raw=True,
        )
        self._process_timer = self.create_timer(
            p["process_period_s"],
            self.guarded_timer("keypoint processing", self._process_pending),
            clock=steady_clock(),
        )  # runs under use_sim_time without /clock
        self._process_timer.cancel()  # armed only while a message is parked (no idle wake-ups)
        source = f"CameraInfo on {left}/{right}" if left else "parameters"
        self.get_logger().info(
            f"ready: strategy {p['strategy']}, intrinsics from {source}, "
            f"kernels {BACKEND} (warm-up {warm_s:.2f} s)"
        )

    def _camera_from_params(self) -> StereoCamera:
        p = self.params
        try:
            return StereoCamera(
                fu=p["fu"],
                fv=p["fv"],
                cu=p["cu"],
                cv=p["cv"],
                baseline=p["baseline"],
                sigma_u=p["pixel_sigma_u"],
                sigma_v=p["pixel_sigma_v"],
                pixel_correlation=p["pixel_correlation"],
            )
        except InvalidMeasurement as err:
            raise ParameterError(f"camera parameters fu..pixel_sigma_v: {err}") from err

    def check_params(self, values: dict) -> str | None:
        """Refuse a set whose noise model cannot be built (finite, positive definite
        covariance of paper 001 eq 40 from the camera and the pixel sigmas)."""
        problem = super().check_params(values)
        if problem:
            return problem
        try:
            camera = (
                replace(
                    self.camera, sigma_u=values["pixel_sigma_u"], sigma_v=values["pixel_sigma_v"]
                )
                if (self.camera is not None and values["camera_info_left_topic"])
                else StereoCamera(
                    fu=values["fu"],
                    fv=values["fv"],
                    cu=values["cu"],
                    cv=values["cv"],
                    baseline=values["baseline"],
                    sigma_u=values["pixel_sigma_u"],
                    sigma_v=values["pixel_sigma_v"],
                    pixel_correlation=values["pixel_correlation"],
                )
            )
            cov = intermediate_covariance(camera)
            np.linalg.cholesky(cov)
            if not np.all(np.isfinite(np.linalg.inv(cov))):
                raise ValueError("the information matrix is not finite")
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as err:
            return f"pixel noise model refused: {type(err).__name__}: {err}"
        return None

    def on_map_changed(self) -> None:
        self._rebuild()

    def on_params_changed(self, names) -> None:
        """New thresholds / noise: rebuild the estimator (validated before by check_params)."""
        if self.camera is not None and not self.params["camera_info_left_topic"]:
            self.camera = self._camera_from_params()
        elif self.camera is not None and {"pixel_sigma_u", "pixel_sigma_v"} & set(names):
            self.camera = replace(
                self.camera,
                sigma_u=self.params["pixel_sigma_u"],
                sigma_v=self.params["pixel_sigma_v"],
            )
        try:
            self._estimator = make_stereo_localizer(
                self.params, self.camera or self._camera_from_params()
            ).estimator
        except EstimatorSetupError as err:
            self._setup_error = str(err)
            return
        self._rebuild()

    def _rebuild(self) -> None:
        self._localizer, self._setup_error = None, ""
        if self.camera is not None and self.point_map is not None:
            try:
                self._localizer = make_stereo_localizer(
                    self.params, self.camera, self.point_map, self._estimator
                )
            except EstimatorSetupError as err:
                self._setup_error = str(err)
                self.get_logger().error(f"estimator not ready: {err}")

    def _on_camera_info(self, side: str, msg: CameraInfo) -> None:
        """Intrinsics from the latest valid CameraInfo of each side: an invalid one (0x0 with
        sizes given, NaN, uncalibrated K or P; camera_info.camera_info_problem) is reported and
        not kept, so the next valid one is used and an invalid one never makes a pose."""
        problem = camera_info_problem(msg, need_size=False)
        if problem:
            self.report_side_input(
                "camera info",
                f"camera info rejected: {side}: {problem}",
                msg.header.stamp,
                "rejected_camera_info",
            )
            return
        self._camera_infos[side] = msg
        if len(self._camera_infos) < 2:
            return
        try:
            camera = stereo_camera_from_camera_info(
                self._camera_infos["left"],
                self._camera_infos["right"],
                self.params["pixel_sigma_u"],
                self.params["pixel_sigma_v"],
            )
            camera = replace(camera, pixel_correlation=self.params["pixel_correlation"])
        except AdapterError as err:
            self.report_side_input(
                "camera info",
                f"camera info rejected: {err}",
                msg.header.stamp,
                "rejected_camera_info",
            )
            return
        if camera != self.camera:
            self.camera = camera
            self.get_logger().info(
                f"intrinsics from CameraInfo: fu {camera.fu:.6g}, fv {camera.fv:.6g}, "
                f"cu {camera.cu:.6g}, cv {camera.cv:.6g} px, baseline {camera.baseline:.6g} m"
            )
            self._rebuild()

    # -- keypoints ------------------------------------------------------------------------------
    def _on_keypoints(self, msg: PointCloud2 | bytes, info: Any) -> None:
        """Newest input wins: a message that arrived while the node was idle (its DDS reception
        time is after the end of the last solve, and nothing is parked) is solved right here;
        one that arrived during a solve is parked, replacing (and counting) an older parked one,
        and the processing timer solves the newest. Without a reception time (e.g. a direct call)
        the message is parked. The timer's event comes after every message that arrived before
        it fired (the EventsExecutor queues events in arrival order), so the messages that
        queued up during a solve are taken (and all but the newest dropped) before the next
        solve. ``msg`` is the serialized message (raw subscription) or a PointCloud2."""
        self.count_queue_drops("keypoints", info)
        if self._pending is not None:
            self.counters["dropped_overload"] += 1
            self._pending = msg
            return
        received = info.get("received_timestamp") if isinstance(info, dict) else None
        if received and received >= self._idle_since_ns:
            self._solve_now(msg)
            return
        self._pending = msg
        executor = self.executor
        if executor is not None and runs_tasks_after_queued_events(executor):
            # EventsExecutor: solve right after the messages queued behind this one are taken
            # (newest wins); its timers fire ~1 ms late behind a busy queue (docs/performance.md)
            executor.create_task(self._process_pending)
        if self._process_timer.is_canceled():
            self._process_timer.reset()  # fallback: at the latest process_period_s from now

    def _process_pending(self) -> None:
        msg, self._pending = self._pending, None
        self._process_timer.cancel()
        if msg is not None:
            self._solve_now(msg)

    def _solve_now(self, msg: PointCloud2 | bytes) -> None:
        try:
            if isinstance(msg, (bytes, bytearray, memoryview)):  # from the raw subscription
                # the members the solve reads, straight from the CDR bytes; anything unusual
                # (or malformed) goes through rclpy's deserialisation, which names the problem
                view = cloud_view_from_cdr(msg)
                if view is not None:
                    self.process_keypoints(view)
                    return
                try:
                    msg = deserialize_message(bytes(msg), PointCloud2)
                except Exception as err:  # noqa: BLE001 - e.g. a truncated CDR buffer
                    self.reject(
                        f"undecodable keypoint message: {type(err).__name__}: {err}",
                        self.get_clock().now().to_msg(),
                    )
                    return
            self.process_keypoints(msg)
        finally:
            self._idle_since_ns = time.time_ns()  # same clock as the DDS reception stamps

    def process_keypoints(self, msg: PointCloud2 | CloudView) -> Estimate:
        """Solve one keypoint message now and publish its certificate (and pose); for replays.
        Never raises: an unexpected error becomes an ERROR certificate with the input's stamp."""
        return self.guarded("keypoints", self._solve_keypoints)(msg)

    def _solve_keypoints(self, msg: PointCloud2 | CloudView) -> Estimate:
        stamp: Time = msg.header.stamp
        backwards = self.stamp_went_backwards(stamp)
        if backwards:
            return self.reject(backwards, stamp)
        n_points = int(msg.width) * int(msg.height)
        if n_points > self.params["max_keypoints"]:
            self.counters["rejected_too_many_keypoints"] += 1
            return self.reject(
                f"keypoint cloud has {n_points} points > max_keypoints "
                f"{self.params['max_keypoints']}",
                stamp,
            )
        try:
            ids, pixels = keypoints_from_cloud(msg)
        except AdapterError as err:
            return self.reject(f"malformed keypoint cloud: {err}", stamp)
        self.accept_stamp(stamp)
        if self.camera is None:
            return self.reject(
                "no camera intrinsics yet (waiting for both CameraInfo messages)", stamp, len(ids)
            )
        if self._setup_error:
            return self.reject(
                f"estimator not ready: {self._setup_error}",
                stamp,
                len(ids),
                status=Status.SOLVER_ERROR,
            )
        if self._localizer is None:
            return self.reject(
                f"no landmark map yet (waiting on '{self.params['map_topic']}')", stamp, len(ids)
            )
        self.last_input_ids = ids
        estimate = self._localizer.localize(ids, pixels, stamp=stamp_to_sec(stamp))
        return self.publish_estimate(estimate, stamp)


def main(args: list[str] | None = None) -> int:
    """Console entry point ``stereo_localizer`` (``ros2 run autotight_ros stereo_localizer``)."""
    return run_node(
        StereoLocalizerNode,
        NODE_NAME,
        args,
        STEREO_PARAMS,
        "Certified stereo-keypoint pose per frame (matrix-weighted Wahba, paper 001).",
    )


if __name__ == "__main__":
    sys.exit(main())
