"""Position-level error floor of range-only fixes, measured against a ground-truth tag position.

Why: on STAR-loc loop-2d-fast_s1 (8 anchors, per-anchor calibration) the inlier fixes have a
chi-square per dof of ~0.7 (the range sigmas are not too small), yet only ~75 % of them lie in
their own 99 % ellipse: the error has a near-constant part of ~7 cm (anchor survey, antenna phase
centres, map frame) that moves the fix without leaving any range residual, so no test on the
ranges can see it (docs/range-robust.md, section 7). The honest covariance is then
``C + p^2 I``; ``p`` is the smallest floor that makes the median squared Mahalanobis distance of
the trusted fixes to the truth equal the chi2(3) median (a median match: a few far fixes do not
drive it, and the 99 % coverage it gives is measured on data it did not see).

This needs ground truth (a calibration run with motion capture); without it no floor is written
and the node adds none.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: chi2(3) median and 0.99 quantile (scipy.stats.chi2.ppf(0.5 / 0.99, 3))
CHI2_3_MEDIAN = 2.365974089
CHI2_3_99 = 11.344866730144373


@dataclass(frozen=True)
class PositionFloor:
    """The fitted floor [m] and what it does on the fixes it was fitted on."""

    sigma_m: float
    n_fixes: int
    coverage99_before: float
    coverage99_after: float
    mean_error_m: tuple[float, float, float]


def _mahalanobis2(d: np.ndarray, covs: np.ndarray, p: float) -> np.ndarray:
    c = covs + (p * p) * np.eye(3)[None]
    return np.einsum("ni,ni->n", d, np.linalg.solve(c, d[..., None])[..., 0])


def fit_position_floor(errors, covariances, max_sigma_m: float = 1.0) -> PositionFloor:
    """Smallest ``p`` in [0, max_sigma_m] with median d^T (C + p^2 I)^-1 d <= chi2(3) median
    (bisection: the distance falls monotonically with p). ``errors`` (n, 3) fix - truth,
    ``covariances`` (n, 3, 3) as published."""
    d = np.asarray(errors, float).reshape(-1, 3)
    covs = np.asarray(covariances, float).reshape(-1, 3, 3)
    ok = np.all(np.isfinite(d), axis=1) & np.all(np.isfinite(covs), axis=(1, 2))
    d, covs = d[ok], covs[ok]
    if len(d) < 10:
        raise ValueError(f"position floor: {len(d)} trusted fixes with truth, need >= 10")
    lo, hi = 0.0, float(max_sigma_m)
    if np.median(_mahalanobis2(d, covs, 0.0)) > CHI2_3_MEDIAN:
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if np.median(_mahalanobis2(d, covs, mid)) > CHI2_3_MEDIAN:
                lo = mid
            else:
                hi = mid
        p = hi
    else:
        p = 0.0
    before = float(np.mean(_mahalanobis2(d, covs, 0.0) <= CHI2_3_99))
    after = float(np.mean(_mahalanobis2(d, covs, p) <= CHI2_3_99))
    mu = d.mean(axis=0)
    return PositionFloor(p, len(d), before, after, (float(mu[0]), float(mu[1]), float(mu[2])))


def measure_position_floor(
    anchor_map, anchor_ids, ranges, sigmas, truth, calibration, robust: bool = True
) -> PositionFloor:
    """Fit the floor on readings (anchor_ids, ranges, sigmas, truth (N, 3) tag positions, NaN rows
    without truth): windows of consecutive readings until an anchor repeats, each solved as the
    node solves it (``calibration`` applied, consensus front end), the truth of a window taken at
    its newest reading (the node's stamp)."""
    from autotight_ros.calibration.range_noise import range_windows
    from autotight_ros.estimators import EstimatorConfig, RangeLocalizer
    from autotight_ros.estimators.range_robust import RobustRangeConfig, RobustRangeLocalizer

    ids = np.asarray(anchor_ids).reshape(-1).astype(np.int64)
    r = np.asarray(ranges, float).reshape(-1)
    s = np.asarray(sigmas, float).reshape(-1)
    gt = np.asarray(truth, float).reshape(-1, 3)
    loc = RobustRangeLocalizer(
        RangeLocalizer(anchor_map, EstimatorConfig()), RobustRangeConfig(enabled=robust)
    )
    errs, covs = [], []
    for w in range_windows(ids, r):
        if len(w) < 4 or not np.all(np.isfinite(gt[w[-1]])):
            continue
        rw, sw = calibration.apply(ids[w], r[w], s[w]) if calibration is not None else (r[w], s[w])
        e = loc.localize(ids[w], rw, sigmas=sw)
        if e.trusted and e.position is not None and e.covariance is not None:
            errs.append(np.asarray(e.position, float).reshape(3) - gt[w[-1]])
            covs.append(np.asarray(e.covariance, float)[:3, :3])
    if not errs:
        raise ValueError("position floor: no trusted fix with ground truth")
    return fit_position_floor(np.array(errs), np.array(covs))
