"""Scores of a replay against ground truth (paper 000 section VII-C).

- Position / rotation error per pose and their RMSE.
- Maximum residual at the ground truth (the noise proxy of fig. 18/19): stereo, the largest pixel
  residual |measured - projected(ground truth)| of the keypoints of the frame; range-only, the
  largest |range - |gt - anchor|| of the window.
- Local-solver classes of fig. 19: for each start, ``global`` = its cost is within
  ``GLOBAL_COST_RTOL`` (relative) of the best cost known for the pose, and tp = certified & global, fp = certified & not
  global, tn = not certified & not global, fn = not certified & global.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from autotight_ros.geometry.so3 import rotation_angle_between
from autotight_ros.geometry.stereo import project
from autotight_ros.types import PointMap, Pose, StereoCamera

#: A local solution is "global" when cost <= best * (1 + GLOBAL_COST_RTOL) + GLOBAL_COST_ATOL
#: (relative, so independent of the cost's units; ATOL only for exactly-zero noise-free costs).
GLOBAL_COST_RTOL = 1e-4
GLOBAL_COST_ATOL = 1e-9
CLASSES = ("tp", "tn", "fn", "fp")


@dataclass
class PoseRecord:
    """One output of the node (one certificate) and its comparison with ground truth."""

    stamp_ns: int
    status: str
    certified: bool
    method: str = ""
    svr: float = math.nan
    rdg: float = math.nan
    cost: float = math.nan
    dual_cost: float = math.nan
    n_measurements: int = 0
    solve_ms: float = math.nan
    reason: str = ""
    position: list | None = None  # estimated position (3) in the map
    quat_xyzw: list | None = None  # estimated orientation (stereo)
    gt_position: list | None = None
    gt_quat_xyzw: list | None = None
    position_error_m: float = math.nan
    rotation_error_deg: float = math.nan
    max_residual: float = math.nan  # px (stereo) or m (range)
    sdp_svr: float = math.nan  # SVR / RDG of the SDP relaxation (local-start study)
    sdp_rdg: float = math.nan
    local_classes: dict = field(default_factory=dict)  # class -> count over the K starts
    consistent: bool = False  # chi2 test of the optimum (estimators/consistency.py)
    trusted: bool = False  # certified and consistent
    chi2: float = math.nan
    chi2_bound: float = math.nan
    n_outliers: int = 0  # landmarks rejected by the RANSAC front end
    outlier_ids: str = ""
    position_mahalanobis2: float = (
        math.nan
    )  # e^T Sigma_pos^-1 e of the position error (published cov)
    radius_pos_m: float = math.nan  # certificate radius (docs/certificate-radius.md)
    radius_rot_deg: float = math.nan
    radius_frame: str = ""  # frame whose pose the radius bounds (published one)
    pose_output: str = ""  # where the pose went: published / withheld / ...
    conf_radius_pos_m: float = math.nan  # confidence radius (estimators/trust.py)
    conf_radius_rot_deg: float = math.nan
    gap_rel_cost: float = math.nan  # (cost - dual_cost) / |cost|
    pixel_lr: float = math.nan  # stereo pixel likelihood ratio (estimators/trust.py)
    pixel_twin_lr: float = math.nan  # second pixel-space minimum minus the best

    def row(self) -> dict:
        d = asdict(self)
        d.pop("local_classes")
        radii = {
            k: d.pop(k)
            for k in (
                "radius_pos_m",
                "radius_rot_deg",
                "radius_frame",
                "pose_output",
                "conf_radius_pos_m",
                "conf_radius_rot_deg",
                "gap_rel_cost",
                "pixel_lr",
                "pixel_twin_lr",
            )
        }  # added columns: last
        for key, n in (("position", 3), ("quat_xyzw", 4), ("gt_position", 3), ("gt_quat_xyzw", 4)):
            vals = d.pop(key)
            names = ("x", "y", "z") if n == 3 else ("qx", "qy", "qz", "qw")
            for k, name in enumerate(names):
                d[f"{key.replace('quat_xyzw', 'orient').replace('position', 'pos')}_{name}"] = (
                    vals[k] if vals is not None else math.nan
                )
        for c in CLASSES:
            d[f"local_{c}"] = self.local_classes.get(c, 0)
        d.update(radii)
        return d


def stereo_max_residual(camera: StereoCamera, landmarks: PointMap, ids, pixels, gt: Pose) -> float:
    """Largest pixel residual (any of u_l, v_l, u_r, v_r) of the known landmarks at ground truth."""
    pts, known = landmarks.lookup(ids)
    if not np.any(known):
        return math.nan
    pred = project(camera, pts[known] @ gt.C.T - gt.t)
    res = np.abs(np.asarray(pixels, dtype=float)[known] - pred)
    return float(np.nanmax(res)) if np.any(np.isfinite(res)) else math.nan


def range_max_residual(anchors: PointMap, anchor_ids, ranges, gt_position) -> float:
    pts, known = anchors.lookup(anchor_ids)
    if not np.any(known):
        return math.nan
    pred = np.linalg.norm(pts[known] - np.asarray(gt_position, dtype=float), axis=1)
    return float(np.max(np.abs(np.asarray(ranges, dtype=float)[known] - pred)))


def pose_errors(position, R_world, gt_position, gt_R_world) -> tuple[float, float]:
    """(position error [m], rotation error [deg]; NaN when either orientation is missing)."""
    e_p = float(np.linalg.norm(np.asarray(position) - np.asarray(gt_position)))
    if R_world is None or gt_R_world is None:
        return e_p, math.nan
    return e_p, math.degrees(rotation_angle_between(R_world, gt_R_world))


#: multiple of the unit round-off in :func:`cost_roundoff`
COST_ROUNDOFF_FACTOR = 1e3


def cost_roundoff(weights, *vectors) -> float:
    """Absolute size of the float round-off in an evaluated cost sum_k r_k^T W_k r_k whose
    residuals are built from the given per-measurement vectors (e.g. landmarks and points,
    (N,3) each): ``COST_ROUNDOFF_FACTOR * eps * sum_k |W_k|_F (sum_v |v_k|)^2``. Two costs that
    differ by less are equal to working precision (noise-free data: both are ~0 and either sign)."""
    W = np.asarray(weights, dtype=float).reshape(-1, 3, 3)
    mag = sum(
        np.linalg.norm(np.asarray(v, dtype=float).reshape(len(W), -1), axis=1) for v in vectors
    )
    return float(
        COST_ROUNDOFF_FACTOR
        * np.finfo(float).eps
        * np.sum(np.linalg.norm(W, axis=(1, 2)) * (1.0 + mag) ** 2)
    )


def is_global(cost: float, sdp_cost: float, atol: float = GLOBAL_COST_ATOL) -> bool:
    """cost within GLOBAL_COST_RTOL (relative) and ``atol`` (absolute: at least the round-off of
    the cost evaluation, :func:`cost_roundoff`) of the best known cost."""
    return cost <= sdp_cost + GLOBAL_COST_RTOL * abs(sdp_cost) + max(atol, GLOBAL_COST_ATOL)


def classify(certified: bool, global_: bool) -> str:
    if certified:
        return "tp" if global_ else "fp"
    return "fn" if global_ else "tn"


def _rmse(values) -> float:
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
    return float(np.sqrt(np.mean(v**2))) if len(v) else math.nan


def _pct(values, q) -> float:
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
    return float(np.percentile(v, q)) if len(v) else math.nan


#: ellipse coverage: a pose is inside its own 99 % ellipse when e^T Sigma^-1 e <= chi2.ppf(0.99, 3)
ELLIPSE_LEVEL = 0.99


def position_mahalanobis2(position, gt_position, covariance) -> float:
    """e^T Sigma_pos^-1 e with Sigma_pos the 3x3 position block of a published 6x6 covariance."""
    S = np.asarray(covariance, dtype=float)[:3, :3]
    e = np.asarray(position, dtype=float) - np.asarray(gt_position, dtype=float)
    try:
        return float(e @ np.linalg.solve(S, e)) if np.all(np.isfinite(S)) else math.nan
    except np.linalg.LinAlgError:
        return math.nan


def ellipse_coverage(records: list[PoseRecord], level: float = ELLIPSE_LEVEL) -> float:
    """% of the records whose position error lies inside their own ``level`` ellipse (3 dof)."""
    from scipy.stats import chi2

    m = [r.position_mahalanobis2 for r in records if np.isfinite(r.position_mahalanobis2)]
    if not m:
        return math.nan
    return 100.0 * float(np.mean(np.asarray(m) <= chi2.ppf(level, 3)))


def trust_summary(with_pose: list[PoseRecord]) -> dict:
    """% consistent / trusted and the errors of trusted poses."""
    trusted = [r for r in with_pose if r.trusted]
    n = len(with_pose)
    pos = [r.position_error_m for r in trusted]
    rot = [r.rotation_error_deg for r in trusted]
    finite = lambda v: [x for x in v if np.isfinite(x)]
    return {
        "n_consistent": sum(1 for r in with_pose if r.consistent),
        "n_trusted": len(trusted),
        "percent_consistent": 100.0 * sum(1 for r in with_pose if r.consistent) / n
        if n
        else math.nan,
        "percent_trusted": 100.0 * len(trusted) / n if n else math.nan,
        "rmse_position_trusted_m": _rmse(pos),
        "median_position_trusted_m": _pct(pos, 50),
        "max_position_trusted_m": max(finite(pos), default=math.nan),
        "max_rotation_trusted_deg": max(finite(rot), default=math.nan),
        "n_outliers": int(sum(r.n_outliers for r in with_pose)),
        "ellipse_coverage_99_trusted": ellipse_coverage(trusted),
    }


def summarize(
    records: list[PoseRecord], n_inputs: int, node: str, extra: dict | None = None
) -> dict:
    """summary.json content: counts, RMSE over poses with ground truth, solve-time percentiles."""
    with_pose = [r for r in records if r.position is not None]
    summary = {
        "node": node,
        "n_inputs": int(n_inputs),
        "n_outputs": len(records),
        "n_poses": len(with_pose),
        "n_certified": sum(1 for r in with_pose if r.certified),
        "n_not_certified": sum(1 for r in with_pose if not r.certified),
        "n_rejected": sum(1 for r in records if r.status == "invalid_input"),
        "n_errors": sum(1 for r in records if r.status == "solver_error"),
        "rmse_position_m": _rmse([r.position_error_m for r in with_pose]),
        "rmse_position_certified_m": _rmse([r.position_error_m for r in with_pose if r.certified]),
        "solve_ms_p50": _pct([r.solve_ms for r in with_pose], 50),
        "solve_ms_p95": _pct([r.solve_ms for r in with_pose], 95),
        "methods": {
            m: sum(1 for r in with_pose if r.method == m)
            for m in sorted({r.method for r in with_pose})
        },
    }
    if node == "stereo":
        summary["rmse_rotation_deg"] = _rmse([r.rotation_error_deg for r in with_pose])
    summary["percent_certified"] = (
        100.0 * summary["n_certified"] / summary["n_poses"] if with_pose else math.nan
    )
    summary.update(trust_summary(with_pose))
    if any(r.local_classes for r in records):
        for c in CLASSES:
            summary[c] = int(sum(r.local_classes.get(c, 0) for r in records))
    summary.update(extra or {})
    return summary
