"""Scoring of a replay: one ``PoseRecord`` per certificate, with the estimate the node published
for it (``estimate`` topic: every estimate, trusted or not) compared with the ground truth."""

from __future__ import annotations

import math

from autotight_ros.types import PointMap

from .metrics import (
    PoseRecord,
    pose_errors,
    position_mahalanobis2,
    range_max_residual,
    stereo_max_residual,
)
from .recording import Recording
from .replay_inputs import InputMessage


def records(
    certificates: list,
    estimates: list,
    rec: Recording,
    inputs: list[InputMessage],
    anchors: PointMap | None,
    node: str,
) -> list[PoseRecord]:
    """``PoseRecord`` of every certificate (and its estimate, matched by stamp)."""
    from autotight_ros.geometry.so3 import matrix_from_quat_xyzw, quat_xyzw_from_matrix
    from msg_adapters.estimates import diagnostic_values, pose_from_msg
    from msg_adapters.stamps import stamp_to_ns

    poses = {stamp_to_ns(p.header.stamp): p for p in estimates}
    by_stamp = {m.stamp_ns: m for m in inputs}
    pending = list(inputs)  # range: readings not yet attributed to a window
    out = []
    for cert in certificates:
        stamp = stamp_to_ns(cert.header.stamp)
        values = diagnostic_values(cert.status[0]) if cert.status else {}
        r = PoseRecord(
            stamp_ns=stamp,
            status=str(values.get("status", "")),
            certified=bool(values.get("certified", False)),
            method=str(values.get("method", "")),
            svr=_f(values.get("svr")),
            rdg=_f(values.get("rdg")),
            cost=_f(values.get("cost")),
            dual_cost=_f(values.get("dual_cost")),
            n_measurements=int(values.get("n_measurements", 0) or 0),
            solve_ms=_f(values.get("solve_ms")),
            reason=str(values.get("reason", "")),
            consistent=bool(values.get("consistent", False)),
            trusted=bool(values.get("trusted", False)),
            chi2=_f(values.get("chi2")),
            chi2_bound=_f(values.get("chi2_bound")),
            n_outliers=int(values.get("n_outliers", 0) or 0),
            outlier_ids=str(values.get("outlier_ids", "")),
            radius_pos_m=_f(values.get("radius_pos_m")),
            radius_rot_deg=_f(values.get("radius_rot_deg")),
            radius_frame=str(values.get("radius_frame", "")),
            pose_output=str(values.get("pose_output", "")),
            conf_radius_pos_m=_f(values.get("conf_radius_pos_m")),
            conf_radius_rot_deg=_f(values.get("conf_radius_rot_deg")),
            gap_rel_cost=_f(values.get("gap_rel_cost")),
            pixel_lr=_f(values.get("pixel_lr")),
            pixel_twin_lr=_f(values.get("pixel_twin_lr")),
        )
        pose = poses.get(stamp)
        R_est = None
        if pose is not None:
            position, R_est, pose_cov = pose_from_msg(pose)
            r.position = position.tolist()
            if node == "stereo":
                r.quat_xyzw = quat_xyzw_from_matrix(R_est).tolist()
        if node == "stereo":
            gt = rec.gt_pose_at(stamp)
            msg = by_stamp.get(stamp)
            if gt is not None:
                r.gt_position = gt.position.tolist()
                r.gt_quat_xyzw = quat_xyzw_from_matrix(gt.R_world_cam).tolist()
                if msg is not None:
                    r.max_residual = stereo_max_residual(
                        rec.camera, rec.landmarks, *msg.payload, gt
                    )
                if pose is not None:
                    r.position_error_m, r.rotation_error_deg = pose_errors(
                        position, R_est, gt.position, matrix_from_quat_xyzw(r.gt_quat_xyzw)
                    )
                    r.position_mahalanobis2 = position_mahalanobis2(position, gt.position, pose_cov)
        else:
            window = [m for m in pending if m.stamp_ns <= stamp]
            pending = [m for m in pending if m.stamp_ns > stamp]
            gt = rec.gt_tag_position_at(stamp)
            if gt is not None:
                r.gt_position = gt.tolist()
                if window:
                    ids = [m.payload[0] for m in window]
                    rng_vals = [m.payload[1] for m in window]
                    r.max_residual = range_max_residual(anchors, ids, rng_vals, gt)
                if pose is not None:
                    r.position_error_m, _ = pose_errors(position, None, gt, None)
                    r.position_mahalanobis2 = position_mahalanobis2(position, gt, pose_cov)
            r._window = window  # used by the local-start study
        r._input = by_stamp.get(stamp) if node == "stereo" else None
        out.append(r)
    return out


def _f(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan
