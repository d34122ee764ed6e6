"""Frame outputs of the localizers: ``TransformStamped`` (for tf), ``nav_msgs/Odometry``,
``nav_msgs/Path`` poses and a ``visualization_msgs/MarkerArray`` of the map (REP-103/105)."""
from __future__ import annotations

from typing import Iterable

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, TransformStamped
from nav_msgs.msg import Odometry
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from autotight_ros.geometry.frames import Transform
from autotight_ros.types import PointMap

from .estimates import UNKNOWN_VARIANCE

# Marker colours (r, g, b, a): used in the last certified pose, seen in the last (uncertified)
# input, not seen in the last input.
USED_CERTIFIED = (0.1, 0.8, 0.1, 1.0)
USED_UNCERTIFIED = (1.0, 0.7, 0.0, 1.0)
UNUSED = (0.5, 0.5, 0.5, 0.6)


def transform_msg(a_T_b: Transform, stamp: Time, parent: str, child: str) -> TransformStamped:
    msg = TransformStamped(header=Header(stamp=stamp, frame_id=parent), child_frame_id=child)
    tr = msg.transform
    tr.translation.x, tr.translation.y, tr.translation.z = (float(v) for v in a_T_b.t)
    tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w = (float(v) for v in a_T_b.quaternion())
    return msg


def transform_from_msg(msg) -> Transform:
    """Transform of a ``TransformStamped`` (or of a ``geometry_msgs/Pose``)."""
    if hasattr(msg, "transform"):
        t, q = msg.transform.translation, msg.transform.rotation
    else:
        t, q = msg.position, msg.orientation
    return Transform.from_xyz_quat([t.x, t.y, t.z, q.x, q.y, q.z, q.w])


def odometry_msg(pose: PoseWithCovarianceStamped, child_frame: str) -> Odometry:
    """Odometry of a pose message: same header, pose and covariance; twist unknown."""
    msg = Odometry(header=pose.header, child_frame_id=child_frame)
    msg.pose = pose.pose
    msg.twist.covariance = np.diag(np.full(6, UNKNOWN_VARIANCE)).reshape(-1).tolist()
    return msg


def path_pose(pose: PoseWithCovarianceStamped) -> PoseStamped:
    return PoseStamped(header=pose.header, pose=pose.pose.pose)


def map_markers(point_map: PointMap, frame_id: str, stamp: Time, used_ids: Iterable[int],
                certified: bool, scale: float = 0.1) -> MarkerArray:
    """One sphere per map point (``ns`` 'map', marker id = point id) coloured by use."""
    used = {int(i) for i in used_ids}
    colour_used = USED_CERTIFIED if certified else USED_UNCERTIFIED
    array = MarkerArray()
    for ident, point in zip(point_map.ids, point_map.points):
        m = Marker(header=Header(stamp=stamp, frame_id=frame_id), ns="map", id=int(ident),
                   type=Marker.SPHERE, action=Marker.ADD)
        m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in point)
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = float(scale)
        m.color = ColorRGBA(**dict(zip("rgba", colour_used if int(ident) in used else UNUSED)))
        array.markers.append(m)
    return array
