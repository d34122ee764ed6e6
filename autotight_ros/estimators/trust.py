"""The trust decision: certified, consistent and confident (docs/trust.md).

``Estimate.trusted`` (types.py) is True only when all three hold:

- **certified**: the certificate (gap + radius, docs/certificate-radius.md) proves the pose is
  the global optimum of the estimator's cost;
- **consistent**: the consistency test *ran* and passed (``estimators/consistency.py``; stereo in
  pixel space, ``estimators/pixel_consistency.py``); a test that cannot run (no degrees of
  freedom, no noise model) gives ``consistent = None``: not trusted, the reason says why;
- **confident**: the certified confidence radius (``sdp/confidence.py``) -- a bound on the
  distance to every pose whose cost is within ``delta = chi2.ppf(level, 6)`` of the estimate's --
  is below ``conf_radius_max_pos_m`` / ``conf_radius_max_rot_deg``, so that a second pose that
  explains the data about as well (planar flip, mirror twin, weak geometry) is never trusted.

Stereo (paper 001 Problem 18 with the appendix E camera): the confidence radius is computed on a
freshly conditioned copy of the problem with the estimator's constraint set.
"""

from __future__ import annotations

import math
import weakref

import numpy as np

from autotight_ros.estimators import pixel_consistency
from autotight_ros.estimators.consistency import apply_test, chi2_bound
from autotight_ros.problems.wahba import condition_wahba, wahba_cost_matrix
from autotight_ros.sdp.confidence import block_confidence_radii
from autotight_ros.sdp.radius import rotation_radius_deg
from autotight_ros.types import Estimate, WahbaMeasurements

#: pose parameters of a stereo pose / a range-only position (dof of the likelihood-ratio region)
POSE_PARAMETERS = 6
POSITION_PARAMETERS = 3
NOT_CONFIDENT_NOTE = "not confident"

_CERTIFIERS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def confidence_delta(level: float, n_parameters: int) -> float:
    """delta = chi2.ppf(level, n_parameters): the likelihood-ratio region of a chi-square cost."""
    return chi2_bound(n_parameters, level)


def _wahba_certifier(estimator, meas: WahbaMeasurements):
    """The estimator's Certifier (its shared SolverCore), else one built from its provider."""
    core = getattr(estimator, "_core", None)
    cert = getattr(core, "certifier", None)
    if cert is not None:
        return cert
    cached = _CERTIFIERS.get(estimator)
    if cached is not None:
        return cached
    from autotight_ros.constraints.check import checked_constraints
    from autotight_ros.problems.wahba_frame import RotationFrame
    from autotight_ros.sdp.certificate import Certifier

    params = {"landmarks": meas.landmarks} if estimator.provider.depends_on_parameters else None
    As = checked_constraints(estimator.provider, estimator.lifter, params)
    cert = Certifier(
        estimator.lifter.get_A0(),
        As,
        estimator.config.thresholds,
        estimator.config.sdp,
        frame=RotationFrame.detect,
    )
    if params is None:
        _CERTIFIERS[estimator] = cert
    return cert


def _wahba_norm_bound(Q: np.ndarray):
    """``c -> B >= |x|^2`` for feasible x of cost <= c (the bound of docs/core-sdp.md:
    ``|x|^2 <= 4 + (sqrt(c / lambda_min(sum W)) + |M|_2 sqrt 3 + |t_0|)^2``)."""
    Wsum = 0.5 * (Q[9:12, 9:12] + Q[9:12, 9:12].T)
    Mt = np.linalg.solve(Wsum, Q[9:12, :])
    M, t0 = -Mt[:, :9], Mt[:, 12]
    wmin = float(np.linalg.eigvalsh(Wsum)[0])
    if not wmin > 0:
        raise np.linalg.LinAlgError("sum of the weights is not positive definite")
    tc = float(np.linalg.norm(M, 2)) * math.sqrt(3.0) + float(np.linalg.norm(t0))
    return lambda c: 4.0 + (math.sqrt(max(c, 0.0) / wmin) + tc) ** 2


def wahba_confidence_radius(
    estimator, meas: WahbaMeasurements, est: Estimate, delta: float
) -> tuple[float, float]:
    """(conf_radius_pos_m, conf_radius_rot_deg) of a Wahba estimate: every pose whose Wahba cost
    is within ``delta`` of the estimate's lies within these of it (docs/certificate-radius.md,
    "Confidence radius"). (inf, inf) when nothing can be proved."""
    if est.pose is None:
        return math.inf, math.inf
    cm, cond = condition_wahba(meas)
    pose_c = cond.to_conditioned(est.pose)
    # shift the measured points so that the conditioned translation is 0 at the estimate
    points = cm.points + pose_c.t
    Q = wahba_cost_matrix(cm.landmarks, points, 0.5 * (cm.weights + np.swapaxes(cm.weights, 1, 2)))
    x = np.concatenate([pose_c.C.T.reshape(9), np.zeros(3), [1.0]])
    try:
        bound = _wahba_norm_bound(Q)
        r_c, r_t = block_confidence_radii(
            _wahba_certifier(estimator, meas), Q, x, delta, bound, (range(9), range(9, 12))
        )
    except (np.linalg.LinAlgError, ValueError, ArithmeticError):
        return math.inf, math.inf
    # p = s C^T u + m_bar (u = t'' + t'): |dp| <= s (|du| + |dC|_F |u|)
    u = float(np.linalg.norm(pose_c.t))
    return cond.scale * (r_t + r_c * u), rotation_radius_deg(r_c)


def decide(
    est: Estimate,
    max_pos_m: float,
    max_rot_deg: float,
    min_measurements: int = 1,
    max_pixel_lr: float = math.inf,
) -> Estimate:
    """Set ``est.confident`` from its confidence radius and the limits, from the number of
    measurements (fewer than ``min_measurements`` are never confident) and, for stereo, from the
    pixel likelihood ratio ``est.pixel_lr`` (pixel cost at the estimate minus that at the
    pixel-space optimum; above ``max_pixel_lr`` the pixels prefer another pose: not confident)
    and ``est.pixel_twin_lr`` (a second, distinct pixel-space minimum within ``max_pixel_lr`` of
    the best: the data admit two poses, not confident);
    the reason names a certified estimate that is not confident."""
    if not est.ok:
        return est
    pos, rot = est.conf_radius_pos_m, est.conf_radius_rot_deg
    over = []
    if est.n_measurements < min_measurements:
        over.append(f"{est.n_measurements} landmarks < min_trusted_measurements {min_measurements}")
    if math.isfinite(max_pixel_lr) and not est.pixel_lr <= max_pixel_lr:
        over.append(
            f"pixel likelihood ratio {est.pixel_lr:.3g} > {max_pixel_lr:.3g}: "
            "the pixels prefer another pose"
        )
    if math.isfinite(max_pixel_lr) and est.pixel_twin_lr <= max_pixel_lr:
        over.append(
            f"a second pixel-space minimum (planar twin) within {est.pixel_twin_lr:.3g} "
            f"<= {max_pixel_lr:.3g} of the best"
        )
    if math.isfinite(max_pos_m) and not pos <= max_pos_m:
        over.append(f"confidence radius {pos:.3g} m > {max_pos_m:g} m")
    if math.isfinite(max_rot_deg) and not (rot <= max_rot_deg or math.isnan(rot)):
        over.append(f"confidence rotation radius {rot:.3g} deg > {max_rot_deg:g} deg")
    est.confident = not over
    if over and est.certified:
        note = f"{NOT_CONFIDENT_NOTE} ({', '.join(over)})"
        est.reason = f"{est.reason}; {note}" if est.reason else note
    return est


def trust_reason(est: Estimate) -> str:
    """One line: why ``est`` is (not) trusted."""
    if est.trusted:
        return "trusted"
    if not est.certified:
        return "not certified"
    if est.consistent is None:
        return "consistency not tested"
    if not est.consistent:
        return "inconsistent with the noise model"
    return "not confident (confidence radius above its limits)"


def gap_rel_cost(cost: float, dual_cost: float) -> float:
    """(cost - dual_cost) / |cost|: the gap relative to the published cost (NaN at cost 0)."""
    if not (math.isfinite(cost) and math.isfinite(dual_cost)) or cost == 0.0:
        return math.nan
    return float((cost - dual_cost) / abs(cost))


RECTIFICATION_REASON = pixel_consistency.RECTIFICATION_REASON


def rectified_rows(camera, ids, pixels, max_sigmas: float):
    """(ids, pixels, number refused) without the rows that fail the rectification test
    (``pixel_consistency.rectification_mask``); malformed input is passed on untouched so that
    the front end reports it."""
    try:
        ids_a = np.asarray(ids).reshape(-1)
        px = np.asarray(pixels, dtype=float)
    except (TypeError, ValueError):
        return ids, pixels, 0
    if px.ndim != 2 or px.shape != (len(ids_a), 4):
        return ids, pixels, 0
    ok = pixel_consistency.rectification_mask(camera, px, max_sigmas)
    if ok.all():
        return ids_a, px, 0
    return ids_a[ok], px[ok], int(np.sum(~ok))


def assess_stereo(
    est: Estimate, meas: WahbaMeasurements, localizer, ids, pixels, outlier_ids
) -> Estimate:
    """Consistency, covariance and confidence of a stereo estimate (module docstring).

    Pixel fit on every landmark of the frame with a known id and finite pixels that RANSAC kept
    (also those the triangulation dropped for a non-positive disparity: a valid pixel
    measurement under eq 38, leaving it out biases the fit). The published covariance is the
    pixel-space covariance of the fit plus ``D D^T`` (D: estimate minus pixel fit), the mean
    squared error of the estimate about the efficient pixel-space estimate."""
    if not est.ok or est.pose is None:
        return est
    config, camera = localizer.config, localizer.camera
    ids = np.asarray(ids).reshape(-1)
    px = np.asarray(pixels, dtype=float).reshape(-1, 4)
    landmarks, known = localizer.map.lookup(ids)
    use = known & np.all(np.isfinite(px), axis=1)
    if len(outlier_ids):
        use &= ~np.isin(ids, np.asarray(outlier_ids))
    bound = chi2_bound(max(4 * int(np.sum(use)) - 6, 0), config.consistency_level)
    lr_bound = confidence_delta(config.consistency_level, POSE_PARAMETERS)
    fit = pixel_consistency.refine(
        camera, landmarks[use], px[use], est.pose, restart_above=bound, delta=lr_bound
    )
    if fit.pose is None:
        est.chi2_dof = fit.dof
        est.chi2, est.consistent = math.inf, False
        est.chi2_bound = chi2_bound(fit.dof, config.consistency_level)
        note = f"inconsistent with the noise model ({fit.reason})"
        est.reason = f"{est.reason}; {note}" if est.reason else note
    else:
        apply_test(est, fit.chi2, fit.dof, config.consistency_level)
        est.pixel_lr = float(max(fit.likelihood_ratio, 0.0))
        est.pixel_twin_lr = float(fit.twin_lr)
        P = fit.covariance_fit
        if P is not None and math.isfinite(fit.chi2_at_estimate):
            D = pixel_consistency.chart_difference(fit.pose, est.pose)
            est.covariance = P + np.outer(D, D)
    est.gap_rel_cost = gap_rel_cost(est.cost, est.dual_cost)
    gated = math.isfinite(config.conf_radius_max_pos_m) or math.isfinite(
        config.conf_radius_max_rot_deg
    )
    if est.certified and (gated or config.always_conf_radius):
        # ~1 ms per pose (a second certificate); computed when a limit uses it or when asked
        delta = confidence_delta(config.consistency_level, POSE_PARAMETERS)
        est.conf_radius_pos_m, est.conf_radius_rot_deg = wahba_confidence_radius(
            localizer.estimator, meas, est, delta
        )
    return decide(
        est,
        config.conf_radius_max_pos_m,
        config.conf_radius_max_rot_deg,
        config.min_trusted_measurements,
        max_pixel_lr=lr_bound,
    )
