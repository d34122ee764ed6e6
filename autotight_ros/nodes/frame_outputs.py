"""Frames and the frame outputs of a localizer (REP-103/105): the pose of ``base_frame`` (or of the
sensor when no base is given) in ``map_frame``, ``odometry`` (nav_msgs/Odometry), ``path``
(nav_msgs/Path of trusted poses: certified and consistent), ``map_markers`` (visualization_msgs/MarkerArray of
the map coloured by use in the last input) and tf.

What a robot acts on follows ``trusted`` (docs/nodes.md "What each topic carries"): ``pose``,
``odometry``, tf and ``path`` carry trusted estimates only. ``publish_untrusted`` adds the others
to ``pose`` and ``odometry`` with the covariance times ``untrusted_covariance_scale`` (never to tf
or path: they have no covariance to say so); ``publish_estimate`` publishes every estimate with
its own covariance on ``estimate``. The certificate diagnostic carries every estimate, its radius
in the published frame (``radius_frame``) and where its pose went (``pose_output``).

tf is broadcast through ``tf2_ros`` where it is importable (a ROS install); the PyPI wheels have no
tf2 (and no tf2_msgs), so there the node says so once at start and keeps serving the topics. Without
tf2 the ``odom -> base`` transform is read from ``nav_msgs/Odometry`` on ``odom_topic``.

tf (needs ``publish_tf`` and a non-empty ``base_frame``): ``map_frame -> base_frame``, or
``map_frame -> odom_frame`` = (map -> base) * (odom -> base)^-1 with the latest ``odom -> base``
when ``odom_frame`` is set (REP-105, as robot_localization and AMCL do). With ``base_frame`` empty
nothing is broadcast: ``map -> <sensor frame>`` would give the sensor frame (which a URDF already
parents on the robot) a second parent.

``base_frame -> sensor frame`` (stereo: the camera extrinsic) is read from tf where ``tf2_ros`` is
importable (the static transforms of robot_state_publisher); the ``base_T_<sensor>`` parameter is
the fallback where tf2 is missing or tf has no such transform. Without tf2 (the PyPI wheels have
no tf2_ros or tf2_msgs) the node says so once at start, keeps serving the topics, and reads
``odom -> base`` from nav_msgs/Odometry on ``odom_topic``.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Iterable
from dataclasses import replace
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry, Path
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from autotight_ros.geometry.frames import Transform, base_in_map, radius_through_lever
from autotight_ros.types import Estimate, PointMap
from msg_adapters.frames import (
    MapMarkers,
    odometry_msg,
    path_pose,
    transform_from_msg,
    transform_msg,
    transform_msg_from_pose,
)

from .params import Param, ParameterError
from .qos import latched_map_qos, output_qos, sensor_input_qos

IDENTITY_XYZ_QUAT = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]

#: largest disagreement between tf and the ``base_T_<sensor>`` parameter that is not reported
EXTRINSIC_TOLERANCE_M, EXTRINSIC_TOLERANCE_RAD = 1e-3, 1e-3


def import_tf2() -> tuple[Any, str]:
    """(the ``tf2_ros`` module or None, why not): imported when a node starts, not at import."""
    try:
        import tf2_ros
    except ImportError as err:  # depends on the installation: a ROS install has tf2_ros
        return None, str(err)
    return tf2_ros, ""


def _not_blank(value: str) -> str | None:
    return "must not be empty" if not value.strip() else None


def _xyz_quat(value) -> str | None:
    try:
        Transform.from_xyz_quat(value)
    except ValueError as err:
        return str(err)
    return None


def frame_params(sensor_param: str, sensor_default: str, extrinsic: bool) -> list[Param]:
    """Frame parameters; ``extrinsic`` adds ``base_T_<sensor>`` (stereo: base_T_camera)."""
    params = [
        Param(
            sensor_param,
            sensor_default,
            "frame of the sensor whose pose is estimated",
            check=_not_blank,
        ),
        Param(
            "base_frame",
            "",
            "robot base frame to publish (REP-105); empty: publish the sensor frame",
        ),
        Param(
            "odom_frame",
            "",
            "odometry frame; set: broadcast map->odom composed with the "
            "latest odom->base instead of map->base",
        ),
        Param(
            "odom_topic", "odom", "nav_msgs/Odometry giving odom->base where tf2 is not available"
        ),
        Param(
            "publish_tf",
            True,
            "broadcast map->base_frame (or map->odom_frame); needs "
            "tf2_ros and a non-empty base_frame (with base_frame empty nothing is broadcast: "
            "map->sensor would give the sensor frame a second parent)",
        ),
        Param(
            "path_length",
            1000,
            "poses kept in the path output (0: no path)",
            at_least=0,
            at_most=1_000_000,
        ),
        Param(
            "publish_estimate",
            False,
            "also publish every estimate with a pose, trusted or "
            "not, with its own covariance on 'estimate' (the certificate says which is trusted)",
        ),
        Param(
            "publish_untrusted",
            False,
            "publish estimates that are not trusted on pose and "
            "odometry too, covariance x untrusted_covariance_scale (never on tf or path)",
            dynamic=True,
        ),
        Param(
            "untrusted_covariance_scale",
            100.0,
            "factor on the covariance of an untrusted "
            "estimate on pose and odometry (publish_untrusted)",
            at_least=1.0,
            at_most=1e12,
            dynamic=True,
        ),
        Param(
            "visualization_period_s",
            0.5,
            "path and map_markers are published at most this "
            "often [s of wall time] (0: with every pose); the path still records every "
            "trusted pose",
            at_least=0.0,
            at_most=86_400.0,
        ),
    ]
    if extrinsic:
        name = "base_T_" + sensor_param.removesuffix("_frame")
        params.insert(
            2,
            Param(
                name,
                list(IDENTITY_XYZ_QUAT),
                f"pose of {sensor_param} in base_frame [x, y, z, qx, qy, qz, qw]",
                check=_xyz_quat,
            ),
        )
    return params


#: (position [m], rotation [deg]) radius fields of an Estimate bounded in the sensor frame
RADIUS_FIELDS = (("radius_pos_m", "radius_rot_deg"), ("conf_radius_pos_m", "conf_radius_rot_deg"))


def estimate_in_base(estimate: Estimate, base_T_sensor: Transform) -> Estimate:
    """``estimate`` of the sensor moved to the base: pose ``map_T_sensor inv(base_T_sensor)``,
    covariance through the lever-arm Jacobian (``base_in_map``), and every radius of
    :data:`RADIUS_FIELDS` the estimate has through :func:`radius_through_lever` (rotation radii
    unchanged), so the published radius bounds the published frame's pose."""
    if estimate.pose is None:
        return estimate
    map_T_base, cov = base_in_map(
        Transform.from_pose(estimate.pose), base_T_sensor, estimate.covariance
    )
    lever = float(np.linalg.norm(base_T_sensor.t))
    radii = {
        pos: radius_through_lever(getattr(estimate, pos), getattr(estimate, rot), lever)
        for pos, rot in RADIUS_FIELDS
        if hasattr(estimate, pos) and hasattr(estimate, rot)
    }
    return replace(estimate, pose=map_T_base.to_pose(), covariance=cov, **radii)


class FrameOutputs:
    """Publishers and tf of one localizer node; :meth:`publish` after every estimate."""

    def __init__(self, node, params: dict[str, Any], sensor_param: str, depth: int) -> None:
        self.node = node
        self.map_frame = params["map_frame"]
        self.sensor_frame = params[sensor_param]
        self.base_frame = params["base_frame"] or self.sensor_frame
        self.odom_frame = params["odom_frame"]
        extrinsic = "base_T_" + sensor_param.removesuffix("_frame")
        self.base_T_sensor = Transform.from_xyz_quat(params.get(extrinsic, IDENTITY_XYZ_QUAT))
        self._sensor_is_base = self.base_T_sensor.is_identity  # read-only parameter: test once
        if not params["base_frame"] and not self._sensor_is_base:
            raise ParameterError(f"parameter '{extrinsic}' is set but 'base_frame' is empty")
        if self.odom_frame and self.odom_frame in (self.map_frame, self.base_frame):
            raise ParameterError("parameter 'odom_frame' must differ from map_frame and base_frame")
        self.params = params  # the node's dict: run-time changes of dynamic ones apply here
        self.odometry_pub = node.create_publisher(Odometry, "odometry", output_qos(depth))
        self.estimate_pub = (
            node.create_publisher(PoseWithCovarianceStamped, "estimate", output_qos(depth))
            if params["publish_estimate"]
            else None
        )
        self.path_pub = node.create_publisher(Path, "path", output_qos(depth))
        self.markers_pub = node.create_publisher(MarkerArray, "map_markers", latched_map_qos())
        self.path = Path(header=Header(frame_id=self.map_frame))
        # trusted pose messages, the newest ``_path_pending`` of them not yet turned into the
        # PoseStamped of the path (built when a path is published: none without a subscriber)
        self._path_poses: deque = deque(maxlen=max(params["path_length"], 1))
        self._path_pending = 0
        self._path_enabled = params["path_length"] > 0
        self.last_transforms: list = []  # what was (or, without tf2, would have been) broadcast
        self._odom_T_base: Transform | None = None
        self._viz_period_ns = int(params["visualization_period_s"] * 1e9)
        self._last_viz_ns: int | None = None
        self._markers: MapMarkers | None = None
        self._setup_tf(params, node, depth, extrinsic)

    # -- tf: lookups and broadcast ---------------------------------------------------------------
    def _setup_tf(self, params: dict[str, Any], node, depth: int, extrinsic: str) -> None:
        """Broadcaster (``publish_tf`` and a base frame), tf buffer (odom or extrinsic lookups)
        or, without tf2, the Odometry subscription that gives odom -> base."""
        tf2, why = import_tf2()
        self._broadcaster = self._tf_buffer = self._tf_listener = None
        self._extrinsic_name = extrinsic
        self._extrinsic_param = params.get(extrinsic) is not None and not self._sensor_is_base
        self._extrinsic_from_tf: Transform | None = None
        # the extrinsic comes from tf when there is one to look up (stereo, base != sensor)
        self._lookup_extrinsic = bool(
            tf2 is not None
            and extrinsic in params
            and params["base_frame"]
            and params["base_frame"] != self.sensor_frame
        )
        self._tf_sends = bool(params["publish_tf"] and params["base_frame"])
        if params["publish_tf"] and not params["base_frame"]:
            node.get_logger().info(
                f"publish_tf: base_frame is empty, so no tf is broadcast ({self.map_frame} -> "
                f"{self.sensor_frame} would give {self.sensor_frame} a second parent); set "
                "base_frame (and odom_frame on a robot with odometry) to broadcast"
            )
        if tf2 is None and (self._tf_sends or self.odom_frame):
            node.get_logger().warning(
                f"tf2_ros is not importable ({why}): no tf broadcast or lookup; pose, odometry "
                "and path are published as topics"
                + (f", {extrinsic} from the parameter" if extrinsic in params else "")
            )
        if tf2 is None:
            self._lookup_extrinsic = False
            if self.odom_frame:
                guard = getattr(node, "guarded", lambda what, cb: cb)
                node.create_subscription(
                    Odometry,
                    params["odom_topic"],
                    guard("odometry", self._on_odometry),
                    sensor_input_qos(depth),
                )
            return
        if self._tf_sends:
            self._broadcaster = tf2.TransformBroadcaster(node)
        if self.odom_frame or self._lookup_extrinsic:
            self._tf_buffer = tf2.Buffer()
            self._tf_listener = tf2.TransformListener(self._tf_buffer, node)

    def _lookup(self, target: str, source: str, stamp: Time | None = None):
        """``target -> source`` transform message from the tf buffer at ``stamp`` (the latest
        when None or not available at that time); None when tf has none."""
        from rclpy.time import Time as RclpyTime

        times = [RclpyTime()] if stamp is None else [RclpyTime.from_msg(stamp), RclpyTime()]
        for when in times:
            try:
                return self._tf_buffer.lookup_transform(target, source, when)
            except Exception:  # noqa: BLE001 - tf2 lookup / extrapolation errors: try the next
                continue
        return None

    def _base_T_sensor_now(self) -> Transform | None:
        """base -> sensor: from tf (once found it is kept: a sensor mount is static), else the
        parameter when given; None when neither knows it."""
        if not self._lookup_extrinsic:
            return self.base_T_sensor
        if self._extrinsic_from_tf is None:
            msg = self._lookup(self.base_frame, self.sensor_frame)
            if msg is not None:
                self._extrinsic_from_tf = found = transform_from_msg(msg)
                log = self.node.get_logger()
                log.info(
                    f"{self.base_frame} -> {self.sensor_frame} from tf: "
                    f"t {np.round(found.t, 4).tolist()}"
                )
                if self._extrinsic_param and not _same(found, self.base_T_sensor):
                    log.warning(
                        f"parameter '{self._extrinsic_name}' differs from tf's "
                        f"{self.base_frame} -> {self.sensor_frame}: tf is used"
                    )
        if self._extrinsic_from_tf is not None:
            return self._extrinsic_from_tf
        if self._extrinsic_param:
            self.node.get_logger().warning(
                f"no {self.base_frame} -> {self.sensor_frame} in tf yet: parameter "
                f"'{self._extrinsic_name}' used",
                throttle_duration_sec=5.0,
            )
            return self.base_T_sensor
        self.node.get_logger().warning(
            f"no {self.base_frame} -> {self.sensor_frame} in tf yet (and parameter "
            f"'{self._extrinsic_name}' not set): the base pose is not published",
            throttle_duration_sec=5.0,
        )
        return None

    def _on_odometry(self, msg: Odometry) -> None:
        """odom -> base of an Odometry message; a pose that is not a rigid transform (non-finite,
        quaternion not of norm 1) is refused and the last good one kept."""
        try:
            self._odom_T_base = transform_from_msg(msg.pose.pose)
        except ValueError as err:
            report = getattr(self.node, "report_side_input", None)
            if report is not None:
                report(
                    "odometry",
                    f"odometry rejected: {err}; keeping the last good "
                    f"{self.odom_frame} -> {self.base_frame}",
                    msg.header.stamp,
                )

    def _latest_odom_T_base(self, stamp: Time | None = None) -> Transform | None:
        """odom -> base at ``stamp`` (tf; the latest when tf has none at that time), or the
        latest nav_msgs/Odometry without tf2."""
        if self._tf_buffer is None:
            return self._odom_T_base
        msg = self._lookup(self.odom_frame, self.base_frame, stamp)
        if msg is None:
            return None
        try:
            return transform_from_msg(msg)
        except ValueError:  # a non-rigid transform on tf: treated as none
            return None

    # -- pose of the base -----------------------------------------------------------------------
    def to_base(self, estimate: Estimate) -> Estimate:
        """``estimate`` with the pose (and covariance) of base_frame instead of the sensor; no
        pose (reason given) while the base -> sensor transform is unknown."""
        if estimate.pose is None or (self._sensor_is_base and not self._lookup_extrinsic):
            return estimate
        base_T_sensor = self._base_T_sensor_now()
        if base_T_sensor is None:
            why = f"no {self.base_frame} -> {self.sensor_frame} transform (tf) yet"
            return replace(
                estimate,
                pose=None,
                position=None,
                covariance=None,
                reason=f"{estimate.reason}; {why}" if estimate.reason else why,
            )
        if base_T_sensor.is_identity:
            return estimate
        return estimate_in_base(estimate, base_T_sensor)

    # -- outputs --------------------------------------------------------------------------------
    def _visualization_due(self) -> bool:
        """True at most once per ``visualization_period_s`` (large paths/maps cost serialization
        time on every pose otherwise)."""
        now = time.monotonic_ns()
        if self._last_viz_ns is not None and now - self._last_viz_ns < self._viz_period_ns:
            return False
        self._last_viz_ns = now
        return True

    def pose_output(
        self, estimate: Estimate, pose: PoseWithCovarianceStamped | None
    ) -> tuple[str, Any | None]:
        """(``pose_output`` diagnostic value, message for ``pose`` and ``odometry`` or None):
        ``published`` (trusted), ``published_inflated`` (untrusted, ``publish_untrusted``:
        covariance x ``untrusted_covariance_scale``), ``withheld`` (untrusted) or ``none``."""
        if pose is None:
            return "none", None
        if estimate.trusted:
            return "published", pose
        if not self.params["publish_untrusted"]:
            return "withheld", None
        scale = float(self.params["untrusted_covariance_scale"])
        inflated = PoseWithCovarianceStamped(header=pose.header)
        inflated.pose.pose = pose.pose.pose
        inflated.pose.covariance = np.asarray(pose.pose.covariance, dtype=float) * scale
        return "published_inflated", inflated

    def publish_estimate_topic(self, pose: PoseWithCovarianceStamped | None) -> None:
        """Every estimate with a pose on ``estimate`` (``publish_estimate``), trusted or not."""
        if pose is not None and self.estimate_pub is not None:
            self.estimate_pub.publish(pose)

    def publish(
        self,
        estimate: Estimate,
        pose: PoseWithCovarianceStamped | None,
        stamp: Time,
        point_map: PointMap | None,
        used_ids: Iterable[int],
    ) -> None:
        """Odometry of ``pose`` (the message of :meth:`pose_output`: trusted, or untrusted with
        an inflated covariance, or None); tf and path of trusted estimates only; map markers."""
        if pose is not None:
            if self.odometry_pub.get_subscription_count():  # no serialization for nobody
                self.odometry_pub.publish(odometry_msg(pose, self.base_frame))
            # tf and path carry only trusted poses: a robot acts on tf without reading the flag
            if estimate.trusted:
                if self._path_enabled:
                    self._path_poses.append(pose)  # a fresh message per estimate: kept as is
                    self._path_pending = min(self._path_pending + 1, len(self._path_poses))
                self._broadcast(pose, stamp)
        # no serialization for nobody: a subscriber that comes later gets the next one (markers
        # are transient local, so it still gets the latest after that)
        want_markers = point_map is not None and self.markers_pub.get_subscription_count() > 0
        want_path = bool(self._path_poses) and self.path_pub.get_subscription_count() > 0
        if not (want_markers or want_path) or not self._visualization_due():
            return
        if want_markers:
            if self._markers is None or self._markers.source is not point_map:
                self._markers = MapMarkers(point_map, self.map_frame)
            self.markers_pub.publish(self._markers.message(stamp, used_ids, estimate.trusted))
        if want_path:
            self.path.header.stamp = stamp
            self.path.poses = self._path_messages()
            self.path_pub.publish(self.path)

    def _path_messages(self) -> list:
        """The recorded path as PoseStamped messages (those recorded since the last call built
        now, with the header and pose of their pose message: ``path_pose``)."""
        poses, n = self._path_poses, len(self._path_poses)
        for k in range(n - self._path_pending, n):
            poses[k] = path_pose(poses[k])
        self._path_pending = 0
        return list(poses)

    def _broadcast(self, pose: PoseWithCovarianceStamped, stamp: Time) -> None:
        """map -> base, or map -> odom = (map -> base) (odom -> base)^-1 with odom_frame set
        (REP-105); nothing without a base frame (a second parent of the sensor frame)."""
        if not self._tf_sends:
            return
        if self.odom_frame:
            odom_T_base = self._latest_odom_T_base(stamp)
            if odom_T_base is None:
                self.node.get_logger().warning(
                    f"no {self.odom_frame} -> {self.base_frame} transform yet: map -> odom not "
                    "broadcast",
                    throttle_duration_sec=5.0,
                )
                return
            map_T_base = transform_from_msg(pose.pose.pose)
            msg = transform_msg(
                map_T_base @ odom_T_base.inverse(), stamp, self.map_frame, self.odom_frame
            )
        else:
            msg = transform_msg_from_pose(pose, self.base_frame)
        self.last_transforms = [msg]
        if self._broadcaster is not None:
            self._broadcaster.sendTransform(msg)


def _same(a: Transform, b: Transform) -> bool:
    """Equal within EXTRINSIC_TOLERANCE_M / _RAD (translation norm, rotation angle)."""
    cos = (np.trace(a.R.T @ b.R) - 1.0) / 2.0
    angle = float(np.arccos(np.clip(cos, -1.0, 1.0)))
    return bool(
        np.linalg.norm(a.t - b.t) <= EXTRINSIC_TOLERANCE_M and angle <= EXTRINSIC_TOLERANCE_RAD
    )
