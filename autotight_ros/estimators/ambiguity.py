"""Is the certified optimum *the* pose? Ambiguity tests run after a certificate.

A certificate proves that the estimate is the global optimum of the cost, unique within the
published radius (docs/certificate-radius.md). It does not say that the data determine the pose:
another pose may fit *almost* as well. Two named tests (thresholds in
``sdp.settings.TightnessThresholds``):

- range-only mirror (:func:`range_mirror`): the estimate reflected through the anchors' best-fit
  plane is polished by the local solver; if that pose lies farther than ``radius_pos_max_m`` and
  fits the ranges within ``ambiguity_chi2`` (chi-square units of the weighted eq 26, or of the
  unweighted cost divided by its residual variance f / (N - 3)), the fix is ambiguous. Exactly
  coplanar anchors and three ranges always have such an exact twin.
- Wahba rotation (:func:`rotation_not_determined`): the largest 1-sigma rotation std of the
  covariance (paper 001 Lemma 1) above ``max_rotation_std_deg`` (collinear landmarks: rotation
  about their line).
"""

from __future__ import annotations

import math

import numpy as np

from autotight_ros.kernels import radius as _kr


def mirror_through_plane(points: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Reflection of p through the best-fit (least-squares) plane of ``points`` (N, 3)
    (``kernels.radius.mirror_through_plane``)."""
    return _kr.mirror_through_plane(
        np.ascontiguousarray(points, dtype=float), np.ascontiguousarray(p, dtype=float).reshape(3)
    )


def range_mirror(
    prob, theta_c: np.ndarray, cost_c: float, n: int, weighted: bool, scale: float, thresholds
) -> tuple[np.ndarray, float] | None:
    """(mirror position in conditioned units, delta chi-square) when the mirror twin of the
    conditioned estimate ``theta_c`` is ambiguous (module docstring), else None.
    ``prob``: the range ProblemAdapter (local_solve, lift, Q, meas)."""
    anchors = np.asarray(prob.meas.anchors, dtype=float)
    theta = np.asarray(theta_c, dtype=float).reshape(3)
    start = mirror_through_plane(anchors, theta)
    twin = np.asarray(prob.local_solve(start), dtype=float).reshape(3)
    if not np.all(np.isfinite(twin)):
        return None
    x = prob.lift(twin)
    return mirror_verdict(
        twin,
        theta_c,
        float(x @ prob.Q @ x),
        cost_c,
        n,
        weighted,
        scale,
        float(np.linalg.norm(prob.Q)),
        thresholds,
    )


def mirror_verdict(
    twin: np.ndarray,
    theta_c: np.ndarray,
    twin_cost: float,
    cost_c: float,
    n: int,
    weighted: bool,
    scale: float,
    q_norm: float,
    thresholds,
) -> tuple[np.ndarray, float] | None:
    """The decision of :func:`range_mirror` on the polished twin (finite, conditioned units) and
    its cost ``twin_cost`` on the conditioned Q (Frobenius norm ``q_norm``): (twin, delta
    chi-square) when ambiguous, else None."""
    step = twin - theta_c
    if math.sqrt(float(step.dot(step))) * scale <= thresholds.radius_pos_max_m:
        return None
    delta = float(twin_cost) - float(cost_c)
    if not weighted:  # unweighted eq 26: chi-square units through the residual variance
        sigma2 = cost_c / (n - 3) if n > 3 else 0.0
        if not sigma2 > 0:  # no residual to compare with: ambiguous only if it fits exactly too
            exact = delta <= 1e-9 * (1.0 + q_norm)
            return (twin, 0.0) if exact else None
        delta = delta / sigma2
    return (twin, delta) if delta <= thresholds.ambiguity_chi2 else None


def rotation_not_determined(
    covariance: np.ndarray | None, thresholds, top_variance: float | None = None
) -> float | None:
    """Largest rotation std [deg] of a 6x6 pose covariance when above the threshold, else None
    (no covariance: inf). ``top_variance``: the largest eigenvalue of its rotation block when a
    kernel computed it already (``kernels.radius.max_rotation_variance``)."""
    if covariance is None:
        return float("inf")
    cov = np.asarray(covariance, dtype=float)
    if top_variance is not None:
        top = float(top_variance)
    elif cov.shape == (6, 6):  # the kernel reads the 6x6 layout unchecked
        top = float(_kr.max_rotation_variance(np.ascontiguousarray(cov)))
    else:
        raise ValueError(f"pose covariance must be 6x6, got {cov.shape}")
    std = math.degrees(math.sqrt(max(top, 0.0)))
    return std if not std <= thresholds.max_rotation_std_deg else None
