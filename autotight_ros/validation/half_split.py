"""Ground-truth-free check of the published covariance on real stereo data (docs/trust.md).

Each frame's landmarks are split in two halves (alternating in id order); each half is localised
on its own, and the difference of the two estimates is tested against the sum of their published
covariances: ``d^T (Sigma_1 + Sigma_2)^-1 d <= chi2.ppf(0.95, 6)`` (the halves share no
measurement, so their errors are independent). Coverage near 95 % means the covariance is right;
far below, too small. Frames need at least ``2 * min_half`` landmarks. Ground truth, where the
recording has it, is used only for the separate "trusted and off" counts.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from scipy.stats import chi2

from autotight_ros.estimators import EstimatorConfig, StereoLocalizer
from autotight_ros.estimators.pixel_consistency import chart_difference
from autotight_ros.types import PointMap, Pose, StereoCamera
from autotight_ros.validation.trust_scenes import CONF_LIMITS

COVERAGE_LEVEL = 0.95


def half_split(
    camera: StereoCamera,
    landmarks: PointMap,
    frames: Iterable[tuple[np.ndarray, np.ndarray, Pose | None]],
    min_half: int = 4,
    config: EstimatorConfig | None = None,
    max_frames: int | None = None,
) -> dict:
    """Coverage of the half-split test and trust statistics over ``frames`` ((ids, pixels,
    ground-truth pose or None) per frame)."""
    loc = StereoLocalizer(camera, landmarks, config or EstimatorConfig())
    bound = float(chi2.ppf(COVERAGE_LEVEL, 6))
    n_frames = n_full = n_trusted = n_split = n_covered = 0
    d2s, off_trusted, err_trusted = [], 0, []
    n_split_trusted = n_covered_trusted = 0  # frames whose two halves are both trusted
    conf: list[tuple[float, float, float]] = []  # trusted poses: conf radii, error (nan: no truth)
    for k, (ids, px, truth) in enumerate(frames):
        if max_frames is not None and k >= max_frames:
            break
        n_frames += 1
        full = loc.localize(ids, px)
        n_full += bool(full.ok and full.pose is not None)
        n_trusted += bool(full.trusted)
        err = math.nan
        if full.trusted and truth is not None:
            e = chart_difference(truth, full.pose)
            err = float(np.linalg.norm(e[:3]))
            err_trusted.append(err)
            if full.covariance is not None:
                m2 = float(e @ np.linalg.solve(full.covariance, e))
                off_trusted += bool(m2 > 25.0)  # Mahalanobis distance above 5
        if full.trusted and math.isfinite(full.conf_radius_pos_m):
            conf.append((full.conf_radius_pos_m, full.conf_radius_rot_deg, err))
        order = np.argsort(np.asarray(ids))
        if len(order) < 2 * min_half:
            continue
        halves = (order[0::2], order[1::2])
        ests = [loc.localize(np.asarray(ids)[h], np.asarray(px)[h]) for h in halves]
        if not all(
            e.ok and e.pose is not None and e.covariance is not None and e.certified for e in ests
        ):
            continue
        d = chart_difference(ests[0].pose, ests[1].pose)
        S = ests[0].covariance + ests[1].covariance
        try:
            d2 = float(d @ np.linalg.solve(S, d))
        except np.linalg.LinAlgError:
            continue
        n_split += 1
        n_covered += bool(d2 <= bound)
        d2s.append(d2)
        if all(e.trusted for e in ests):
            n_split_trusted += 1
            n_covered_trusted += bool(d2 <= bound)
    return {
        "frames": n_frames,
        "poses": n_full,
        "trusted": n_trusted,
        "percent_trusted_of_poses": 100.0 * n_trusted / n_full if n_full else math.nan,
        "split_frames": n_split,
        "half_split_coverage_95": n_covered / n_split if n_split else math.nan,
        "half_split_mean_d2_over_6": float(np.mean(d2s) / 6.0) if d2s else math.nan,
        "trusted_position_error_p95_m": float(np.percentile(err_trusted, 95))
        if err_trusted
        else math.nan,
        "trusted_position_error_max_m": max(err_trusted) if err_trusted else math.nan,
        "trusted_beyond_5_sigma": off_trusted,
        # the same test on the frames whose two half estimates are both trusted
        "split_frames_trusted_halves": n_split_trusted,
        "half_split_coverage_95_trusted_halves": n_covered_trusted / n_split_trusted
        if n_split_trusted
        else math.nan,
    } | _conf_summary(conf)


def _conf_summary(conf: list) -> dict:
    """Confidence radii of the trusted poses (where computed: ``always_conf_radius``) and how
    many would stay trusted at each gate of ``trust_scenes.CONF_LIMITS``."""
    if not conf:
        return {}
    c = np.array(conf, dtype=float)
    return {
        "conf_radius_trusted_pos_m_p50_p95": [float(v) for v in np.percentile(c[:, 0], [50, 95])],
        "conf_radius_trusted_rot_deg_p50_p95": [float(v) for v in np.percentile(c[:, 1], [50, 95])],
        "conf_radius_trusted_error_outside": int(np.sum(c[:, 2] > c[:, 0])),
        "trusted_at_conf_limits": {
            f"{lp:g} m / {lr:g} deg": int(np.sum((c[:, 0] <= lp) & (c[:, 1] <= lr)))
            for lp, lr in CONF_LIMITS
        },
    }
