"""Stereo facade: ids + rectified pixels + camera + landmark map -> certified pose.

Steps: look up ids in the map (unknown ids dropped) -> triangulate (paper 001 eqs 39-44; invalid
disparities / non-finite pixels dropped) -> optional RANSAC (``ransac``; default method
``points3``: 3-point absolute orientation on the triangulated points with a Mahalanobis chi2 gate,
``estimators/robust_stereo.py``; ``epnp``: cv2.solvePnPRansac on the left pixels) -> minimum
count -> :class:`WahbaEstimator` -> chi2 consistency test (``estimators/consistency.py``).
Too few RANSAC inliers give ``invalid_input`` (no pose, never certified). Never raises on bad
data: returns ``Estimate(status="invalid_input", reason=...)`` with counted drop reasons.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from autotight_ros.estimators import trust
from autotight_ros.estimators.config import EstimatorConfig
from autotight_ros.estimators.robust_stereo import ransac_points
from autotight_ros.estimators.wahba import WahbaEstimator
from autotight_ros.geometry.stereo import DEFAULT_MIN_DISPARITY, intermediate_covariance
from autotight_ros.kernels import stereo_front as _ks
from autotight_ros.types import (
    Estimate,
    InvalidMeasurement,
    PointMap,
    Status,
    StereoCamera,
    WahbaMeasurements,
)

#: smallest usable disparity [px]: a row with d <= this is dropped by rule ("disparity ... <=
#: minimum") in both front ends; 1e-6 px is a depth of fu b / 1e-6 ~ 1e8 m at the shipped
#: intrinsics, and it keeps d^2 of eq 42 far from underflow (the compiled front end divides by it)
MIN_DISPARITY_PX = max(float(DEFAULT_MIN_DISPARITY), 1e-6)

#: drop reasons listed in a diagnostic (most frequent first); the rest are summed (bounded size)
MAX_REASON_KINDS = 5


def _reason_summary(counter: Counter) -> str:
    kinds = sorted(counter.items(), key=lambda kv: (-kv[1], kv[0]))
    text = ", ".join(f"{n} x {why}" for why, n in kinds[:MAX_REASON_KINDS])
    rest = kinds[MAX_REASON_KINDS:]
    if rest:
        text += f", {sum(n for _, n in rest)} x other ({len(rest)} kinds)"
    return text


def information_matrices(covariances) -> tuple[np.ndarray, np.ndarray]:
    """(W_k = Sigma_k^-1 (N,3,3), usable (N,)): rows whose covariance is non-finite or not
    numerically invertible to a positive definite W (tiny disparity: Sigma ~ 1/d^4) are unusable.
    Positive definite means: the Cholesky factorisation of W succeeds (the estimator's test).
    One batched inverse and one batched Cholesky; row by row only when one of them fails."""
    covs = np.asarray(covariances, dtype=float).reshape(-1, 3, 3)
    if len(covs) and np.isfinite(covs).all():
        try:
            W = np.linalg.inv(covs)
            W = 0.5 * (W + np.swapaxes(W, 1, 2))
            if np.isfinite(W).all():
                np.linalg.cholesky(W)
                return W, np.ones(len(covs), dtype=bool)
        except np.linalg.LinAlgError:
            pass
    W = np.zeros_like(covs)
    usable = np.zeros(len(covs), dtype=bool)
    for k, S in enumerate(covs):
        if not np.all(np.isfinite(S)):
            continue
        try:
            Wk = np.linalg.inv(S)
            Wk = 0.5 * (Wk + Wk.T)
            if np.all(np.isfinite(Wk)):
                np.linalg.cholesky(Wk)
                W[k], usable[k] = Wk, True
        except np.linalg.LinAlgError:
            continue
    return W, usable


def ransac_inliers(
    camera: StereoCamera, landmarks, left_pixels, config: EstimatorConfig
) -> np.ndarray:
    """Inlier mask from cv2.solvePnPRansac (world landmarks vs left-image pixels)."""
    import cv2  # optional dependency of the front end only

    K = np.array([[camera.fu, 0.0, camera.cu], [0.0, camera.fv, camera.cv], [0.0, 0.0, 1.0]])
    ok, _, _, inliers = cv2.solvePnPRansac(
        np.ascontiguousarray(landmarks, dtype=np.float64),
        np.ascontiguousarray(left_pixels, dtype=np.float64),
        K,
        None,
        iterationsCount=int(config.ransac_iterations),
        reprojectionError=float(config.ransac_reprojection_px),
        confidence=float(config.ransac_confidence),
        flags=cv2.SOLVEPNP_EPNP,
    )
    mask = np.zeros(len(landmarks), dtype=bool)
    if ok and inliers is not None:
        mask[np.asarray(inliers, dtype=np.intp).reshape(-1)] = True
    return mask


class StereoLocalizer:
    def __init__(
        self,
        camera: StereoCamera,
        landmark_map: PointMap,
        config: EstimatorConfig | None = None,
        estimator: WahbaEstimator | None = None,
    ):
        self.camera, self.map = camera, landmark_map
        self.config = config or EstimatorConfig()
        self.estimator = estimator or WahbaEstimator(self.config)
        self._last_lookup: tuple | None = None  # (map, ids, points, known) of map_lookup
        c = camera  # camera constants of the compiled front end (kernels/stereo_front.py)
        self._front = (
            float(c.fu),
            float(c.fv),
            float(c.cu),
            float(c.cv),
            float(c.baseline),
            np.ascontiguousarray(intermediate_covariance(c)),
            MIN_DISPARITY_PX,
        )

    def map_lookup(self, ids) -> tuple[np.ndarray, np.ndarray]:
        """``self.map.lookup(ids)``; the answer for the ids of the previous call (the front end
        and the trust step look up the same frame) is a copy kept from that call."""
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        last = self._last_lookup
        if last is not None and last[0] is self.map and np.array_equal(last[1], ids):
            return last[2].copy(), last[3].copy()
        landmarks, known = self.map.lookup(ids)
        self._last_lookup = (self.map, ids.copy(), landmarks.copy(), known.copy())
        return landmarks, known

    def measurements(self, ids, pixels) -> tuple[WahbaMeasurements | None, Counter, str]:
        """(measurements or None, drop reasons, error) from raw keypoints."""
        meas, drops, err, _ = self._measurements(ids, pixels)
        return meas, drops, err

    def _measurements(self, ids, pixels):
        """:meth:`measurements` plus notes on what the front end did not do (e.g. a RANSAC
        result that was not used)."""
        drops: Counter = Counter()
        notes: list[str] = []
        ids = np.asarray(ids).reshape(-1)
        pixels = np.asarray(pixels, dtype=float)
        if pixels.ndim != 2 or pixels.shape != (len(ids), 4):
            why = f"pixels must have shape (N, 4) = ({len(ids)}, 4), got {pixels.shape}"
            return None, drops, why, notes
        if len(np.unique(ids)) != len(ids):
            return None, drops, "duplicate landmark ids in one frame", notes
        landmarks, known = self.map_lookup(ids)
        if not known.all():
            drops["unknown landmark id"] += int(np.sum(~known))
            ids, pixels, landmarks = ids[known], pixels[known], landmarks[known]
        # triangulation (paper 001 eqs 39-43), covariance and weights in one compiled call; a
        # code per row says why it is unusable
        points, _, weights, codes = _ks.triangulate_weights(
            np.ascontiguousarray(pixels), *self._front
        )
        if codes.any():
            for k in np.flatnonzero(codes):
                drops[self._drop_reason(int(codes[k]), pixels[k])] += 1
            ok = codes == _ks.USABLE
            ids, landmarks, points, weights = ids[ok], landmarks[ok], points[ok], weights[ok]
        meas = WahbaMeasurements(landmarks=landmarks, points=points, weights=weights, ids=ids)
        return meas, drops, "", notes

    def _drop_reason(self, code: int, px: np.ndarray) -> str:
        """Text of a row code of ``kernels.stereo_front.triangulate_weights``."""
        if code == _ks.NON_FINITE:
            return "non-finite pixel coordinates"
        if code == _ks.LOW_DISPARITY:
            return f"disparity {float(px[0] - px[2]):.3g} px <= minimum {MIN_DISPARITY_PX:.3g} px"
        return "singular triangulation covariance (disparity too small or pixels too large)"

    def robust_inliers(self, meas: WahbaMeasurements, pixels_left=None) -> np.ndarray:
        """Inlier mask of the configured RANSAC method (see module docstring)."""
        c = self.config
        if c.ransac_method == "epnp":
            return ransac_inliers(self.camera, meas.landmarks, pixels_left, c)
        return ransac_points(
            meas.landmarks,
            meas.points,
            meas.weights,
            gate_level=c.ransac_gate_level,
            confidence=c.ransac_confidence,
            max_iterations=c.ransac_max_iterations,
            rng=np.random.default_rng(len(meas)),
        ).inliers

    def _select_inliers(self, meas: WahbaMeasurements, ids, pixels):
        """(inlier measurements, outlier ids) or (None, reason) when too few inliers remain."""
        need = max(4, self.estimator.min_measurements)
        if len(meas) < need:
            return (
                None,
                f"RANSAC needs at least {need} landmarks to test for outliers, got {len(meas)}",
            )
        left = None
        if self.config.ransac_method == "epnp":
            rows = {int(i): k for k, i in enumerate(np.asarray(ids).reshape(-1))}
            idx = np.array([rows[int(i)] for i in np.asarray(meas.ids).reshape(-1)], dtype=np.intp)
            left = np.asarray(pixels, dtype=float)[idx, :2]
        inl = self.robust_inliers(meas, left)
        if inl.sum() < need:
            return None, (
                f"RANSAC ({self.config.ransac_method}) kept {int(inl.sum())} inliers of "
                f"{len(meas)}, need at least {need}: not estimated"
            )
        out_ids = [int(i) for i in np.asarray(meas.ids)[~inl]]
        return WahbaMeasurements(
            landmarks=meas.landmarks[inl],
            points=meas.points[inl],
            weights=meas.weights[inl],
            ids=np.asarray(meas.ids)[inl],
        ), out_ids

    def localize(self, ids, pixels, stamp: float | None = None) -> Estimate:
        ids, pixels, n_rect = trust.rectified_rows(
            self.camera, ids, pixels, self.config.rectification_max_sigma
        )
        try:
            meas, drops, err, notes = self._measurements(ids, pixels)
        except (InvalidMeasurement, ValueError, np.linalg.LinAlgError) as exc:
            meas, drops, err, notes = None, Counter(), str(exc), []
        if n_rect:
            drops[trust.RECTIFICATION_REASON] += n_rect
        n_rej = sum(drops.values())
        if meas is None:
            return Estimate(status=Status.INVALID_INPUT, reason=err, stamp=stamp, n_rejected=n_rej)
        if len(meas) < self.estimator.min_measurements:
            why = f"{len(meas)} usable landmarks, need at least {self.estimator.min_measurements}"
            if drops:
                why += f" (dropped: {_reason_summary(drops)})"
            return Estimate(
                status=Status.INVALID_INPUT,
                reason=why,
                stamp=stamp,
                n_measurements=len(meas),
                n_rejected=n_rej,
            )
        outliers: list = []
        if self.config.ransac:
            sel, extra = self._select_inliers(meas, ids, pixels)
            if sel is None:
                return Estimate(
                    status=Status.INVALID_INPUT,
                    reason=extra,
                    stamp=stamp,
                    n_measurements=len(meas),
                    n_rejected=n_rej,
                )
            meas, outliers = sel, extra
            if outliers:
                drops["RANSAC outlier"] += len(outliers)
                n_rej += len(outliers)
        est = self.estimator.estimate(meas, stamp=stamp)
        trust.assess_stereo(est, meas, self, ids, pixels, outliers)
        est.n_rectification_rejected = n_rect
        est.outlier_ids = outliers
        est.n_rejected = n_rej
        if drops:
            notes = notes + [f"dropped: {_reason_summary(drops)}"]
        for note in notes:
            est.reason = f"{est.reason}; {note}" if est.reason else note
        return est
