"""Estimate -> ``PoseWithCovarianceStamped`` and ``DiagnosticArray`` (and the diagnostic back to a dict).

Pose message (REP-103): position = camera (or UWB tag) position in ``map_frame``; orientation =
quaternion ``x, y, z, w`` of ``R_world_cam = C^T`` (paper 001 eq 5 convention, see types.py);
covariance = 6x6 row-major over ``[x, y, z, rot_x, rot_y, rot_z]`` in the map frame, taken from the
estimate (paper 001 Lemma 1 FIM relation, computed by the estimator). Range-only estimates have no
orientation: identity quaternion and ``UNKNOWN_VARIANCE`` on the rotation block.

Diagnostic levels: OK = trusted (certified and consistent with the noise model),
WARN = certified but "inconsistent with the noise model" (not trusted: the nodes keep its pose
off the robot topics, nodes/frame_outputs.py), not certified, or input rejected; ERROR = the
solver failed (status ``solver_error``).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseWithCovarianceStamped
from scipy.spatial.transform import Rotation
from std_msgs.msg import Header

from autotight_ros.types import Estimate

# Variance [m^2 or rad^2] written for components the estimate does not determine (range-only
# orientation) or when no covariance could be formed; a common ROS convention for "unknown".
UNKNOWN_VARIANCE = 1.0e6

STATUS_LEVELS = {
    "certified": DiagnosticStatus.OK,
    "not_certified": DiagnosticStatus.WARN,
    "invalid_input": DiagnosticStatus.WARN,
    "solver_error": DiagnosticStatus.ERROR,
}
# Key/values every certificate diagnostic carries (design.md), in this order.
CERTIFICATE_KEYS = (
    "certified",
    "status",
    "svr",
    "rdg",
    "cost",
    "dual_cost",
    "n_measurements",
    "n_rejected",
    "method",
    "solve_ms",
    "reason",
    "consistent",
    "trusted",
    "chi2",
    "chi2_bound",
    "chi2_dof",
    "n_outliers",
    "outlier_ids",
)


def has_pose(estimate: Estimate) -> bool:
    """True when ``estimate`` carries a pose or position that may be published."""
    return estimate.ok and (estimate.pose is not None or estimate.position is not None)


def pose_msg_from_estimate(
    estimate: Estimate, stamp: Time, frame_id: str
) -> PoseWithCovarianceStamped | None:
    """Pose message of ``estimate`` stamped ``stamp`` in ``frame_id``; None when it has no pose."""
    if not has_pose(estimate):
        return None
    if estimate.pose is not None:
        position = np.asarray(estimate.pose.position, dtype=float)
        quat = quaternion_xyzw(estimate.pose.R_world_cam)
    else:
        position = np.asarray(estimate.position, dtype=float).reshape(3)
        quat = (0.0, 0.0, 0.0, 1.0)
    msg = PoseWithCovarianceStamped()  # its own header filled (a second Header costs ~5 us)
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    p = msg.pose.pose
    p.position.x, p.position.y, p.position.z = position.tolist()
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = quat
    msg.pose.covariance = covariance_6x6(estimate).reshape(-1)  # float64 (36,): no list copy
    return msg


def quaternion_xyzw(R) -> tuple[float, float, float, float]:
    """Unit quaternion ``(x, y, z, w)`` of the 3x3 rotation matrix ``R``, in plain float arithmetic.

    The same construction as ``scipy.spatial.transform.Rotation.from_matrix`` (the largest of
    ``trace, R_00, R_11, R_22`` picks the stable formula, then normalisation), so the result equals
    scipy's up to round-off; ~30x cheaper per pose than building a scipy ``Rotation`` (about
    0.15 ms in the node's publish path, docs/performance.md "Node").
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(R, dtype=float).tolist()
    trace = r00 + r11 + r22
    biggest = max(r00, r11, r22, trace)
    if biggest == trace:
        q = [r21 - r12, r02 - r20, r10 - r01, 1.0 + trace]
    elif biggest == r00:
        q = [1.0 - trace + 2.0 * r00, r10 + r01, r20 + r02, r21 - r12]
    elif biggest == r11:
        q = [r01 + r10, 1.0 - trace + 2.0 * r11, r21 + r12, r02 - r20]
    else:
        q = [r02 + r20, r12 + r21, 1.0 - trace + 2.0 * r22, r10 - r01]
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm


def covariance_6x6(estimate: Estimate) -> np.ndarray:
    """REP-103 6x6 covariance of ``estimate`` (3x3 position-only blocks padded as unknown)."""
    cov = None if estimate.covariance is None else np.asarray(estimate.covariance, dtype=float)
    if cov is not None and cov.shape == (6, 6) and np.isfinite(cov).all():
        return cov.copy()
    full = np.diag(np.full(6, UNKNOWN_VARIANCE))
    if cov is not None and cov.shape == (3, 3) and np.isfinite(cov).all():
        full[:3, :3] = cov
    return full


def pose_from_msg(msg: PoseWithCovarianceStamped) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(position (3,), R_world_cam (3, 3), covariance (6, 6))`` of a pose message."""
    p = msg.pose.pose
    position = np.array([p.position.x, p.position.y, p.position.z])
    rotation = Rotation.from_quat(
        [p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]
    ).as_matrix()
    return position, rotation, np.asarray(msg.pose.covariance, dtype=float).reshape(6, 6)


def _text(value: Any) -> str:
    kind = type(value)  # the common exact types first (same text as the general rules below)
    if kind is float:
        return format(value, ".9g")
    if kind is str:
        return value
    if kind is int:
        return str(value)
    if isinstance(value, bool) or isinstance(value, np.bool_):
        return "true" if value else "false"
    if isinstance(value, (float, np.floating)):
        return format(float(value), ".9g")
    return str(value)


def _certificate_fields(
    estimate: Estimate, extra: Mapping[str, Any] | None
) -> tuple[int, str, dict[str, Any]]:
    """(level, message, key/values) of the certificate status of ``estimate``."""
    level = STATUS_LEVELS.get(estimate.status, DiagnosticStatus.ERROR)
    inconsistent = estimate.status == "certified" and estimate.consistent is False
    if inconsistent:
        level = DiagnosticStatus.WARN
        message = "certified, inconsistent with the noise model"
    elif estimate.status == "certified":
        message = "certified"
    else:
        message = f"{estimate.status}: {estimate.reason}" if estimate.reason else estimate.status
    solve_ms = estimate.timings.get("total", float("nan")) if estimate.timings else float("nan")
    values = {
        "certified": bool(estimate.certified),
        "status": estimate.status,
        "svr": estimate.svr,
        "rdg": estimate.rdg,
        "cost": estimate.cost,
        "dual_cost": estimate.dual_cost,
        "n_measurements": int(estimate.n_measurements),
        "n_rejected": int(estimate.n_rejected),
        "method": estimate.method,
        "solve_ms": float(solve_ms),
        "reason": estimate.reason,
        "consistent": bool(estimate.consistent),
        "trusted": estimate.trusted,
        "chi2": estimate.chi2,
        "chi2_bound": estimate.chi2_bound,
        "chi2_dof": int(estimate.chi2_dof),
        "n_outliers": len(estimate.outlier_ids),
        "outlier_ids": ",".join(str(i) for i in estimate.outlier_ids),
        # every global optimum lies within these of the pose (certificate-radius.md)
        "radius_pos_m": float(estimate.radius_pos_m),
        "radius_rot_deg": float(estimate.radius_rot_deg),
        # every pose within delta-chi2 of the estimate's cost lies within these (trust.md)
        "conf_radius_pos_m": float(estimate.conf_radius_pos_m),
        "conf_radius_rot_deg": float(estimate.conf_radius_rot_deg),
        "confident": bool(estimate.confident),
        "consistency_tested": estimate.consistent is not None,
        "gap_rel_cost": float(estimate.gap_rel_cost),
        # stereo: pixel cost at the pose minus at the pixel-space optimum (docs/trust.md)
        "pixel_lr": float(estimate.pixel_lr),
        "pixel_twin_lr": float(estimate.pixel_twin_lr),
        "n_rectification_rejected": int(estimate.n_rectification_rejected),
    }
    if estimate.robust:  # range-only robust front end: scope of the certificate
        values["robust"] = estimate.robust
    for stage, ms in (estimate.timings or {}).items():
        if stage != "total":
            values[f"{stage}_ms"] = float(ms)
    values.update(extra or {})
    return level, message, values


def diagnostic_status_from_estimate(
    estimate: Estimate, name: str, hardware_id: str = "", extra: Mapping[str, Any] | None = None
) -> DiagnosticStatus:
    """Certificate status: level from the estimate status, message = 'certified' or the reason."""
    level, message, values = _certificate_fields(estimate, extra)
    return DiagnosticStatus(
        level=level,
        name=name,
        message=message,
        hardware_id=hardware_id,
        values=[KeyValue(key=k, value=_text(v)) for k, v in values.items()],
    )


def diagnostic_array_from_estimate(
    estimate: Estimate,
    stamp: Time,
    name: str,
    hardware_id: str = "",
    extra: Mapping[str, Any] | None = None,
) -> DiagnosticArray:
    """DiagnosticArray with one certificate status, stamped like the input."""
    return DiagnosticArray(
        header=Header(stamp=stamp),
        status=[diagnostic_status_from_estimate(estimate, name, hardware_id, extra)],
    )


class CertificateMessages:
    """:func:`diagnostic_array_from_estimate` for a publisher that sends each message before it
    asks for the next: one ``DiagnosticArray`` and one ``KeyValue`` per key are built once and
    refilled (the content is that of :func:`diagnostic_array_from_estimate`; the message
    returned is valid until the next :meth:`build`, rclpy serialises it in ``publish``)."""

    def __init__(self) -> None:
        self._status = DiagnosticStatus()
        self._array = DiagnosticArray(status=[self._status])
        self._pairs: dict[str, KeyValue] = {}
        self._keys: dict[str, bytes] = {}  # CDR strings of the keys (serialized)
        self._texts: dict[str, bytes] = {}  # ... of value texts seen before ("true", "0", ...)

    def build(
        self,
        estimate: Estimate,
        stamp: Time,
        name: str,
        hardware_id: str = "",
        extra: Mapping[str, Any] | None = None,
    ) -> DiagnosticArray:
        level, message, values = _certificate_fields(estimate, extra)
        st = self._status
        st.level, st.name, st.message, st.hardware_id = level, name, message, hardware_id
        pairs, out = self._pairs, []
        for key, value in values.items():
            kv = pairs.get(key)
            if kv is None:
                kv = pairs[key] = KeyValue(key=key)
            kv.value = _text(value)
            out.append(kv)
        st.values = out
        self._array.header.stamp = stamp
        return self._array

    def serialized(
        self,
        estimate: Estimate,
        stamp: Time,
        name: str,
        hardware_id: str = "",
        extra: Mapping[str, Any] | None = None,
    ) -> bytes | DiagnosticArray:
        """The certificate of :func:`diagnostic_array_from_estimate` as the CDR bytes a
        publisher sends (``Publisher.publish`` takes them as they are): written here instead of
        filled into a message and serialised by rclpy. A text that CDR's NUL-terminated strings
        cannot carry as it is (an embedded NUL, not UTF-8 encodable) gets the message of
        :meth:`build` instead, serialised by rclpy as before."""
        level, message, values = _certificate_fields(estimate, extra)
        try:
            head = [
                _CDR_LE,
                _STAMP.pack(stamp.sec, stamp.nanosec),
                _EMPTY_STRING,  # header.frame_id
                _ONE_STATUS,
                bytes((level[0], 0, 0, 0)),
                _cdr_string(name),
                _cdr_string(message),
                _cdr_string(hardware_id),
                _U32.pack(len(values)),
            ]
            keys, texts, parts = self._keys, self._texts, []
            for key, value in values.items():
                k = keys.get(key)
                if k is None:
                    k = keys[key] = _cdr_string(key)
                text = _text(value)
                v = texts.get(text)
                if v is None:
                    v = _cdr_string(text)
                    if len(texts) < MAX_CACHED_TEXTS:  # bounded: floats rarely repeat
                        texts[text] = v
                parts += (k, v)
        except _NOT_CDR_TEXT:
            return self.build(estimate, stamp, name, hardware_id, extra)
        data = b"".join(head + parts)
        last = parts[-1] if parts else head[-1]
        # no padding after the last member (rclpy's serialisation ends with the last string)
        return data[: len(data) - (len(last) - 4 - _U32.unpack_from(last)[0])] if parts else data


#: value texts whose CDR strings :meth:`CertificateMessages.serialized` keeps
MAX_CACHED_TEXTS = 512
_CDR_LE = b"\x00\x01\x00\x00"  # encapsulation: plain CDR, little endian
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_ONE_STATUS = _U32.pack(1)
_NOT_CDR_TEXT = (ValueError, UnicodeEncodeError, struct.error)


def _cdr_string(text: str) -> bytes:
    """A CDR string (uint32 length with the NUL, UTF-8 bytes, NUL) padded to 4 bytes; raises
    ValueError on an embedded NUL (rosidl would cut the string there)."""
    data = text.encode("utf-8")
    if b"\x00" in data:
        raise ValueError("embedded NUL")
    n = len(data) + 1
    return _U32.pack(n) + data + _PADS[n & 3]


_PADS = {0: b"\x00", 1: b"\x00\x00\x00\x00", 2: b"\x00\x00\x00", 3: b"\x00\x00"}
_EMPTY_STRING = _cdr_string("")


def diagnostic_values(status: DiagnosticStatus) -> dict[str, Any]:
    """Key/values of a certificate status parsed back: booleans, ints and floats where they parse."""
    out: dict[str, Any] = {}
    for kv in status.values:
        out[kv.key] = _parse(kv.value)
    return out


def _parse(text: str) -> Any:
    if text in ("true", "false"):
        return text == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text
