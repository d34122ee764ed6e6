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

import functools
import itertools
import math
import weakref

import numpy as np

from autotight_ros.estimators import pixel_consistency
from autotight_ros.estimators.consistency import apply_test, chi2_bound
from autotight_ros.geometry.so3 import exp_so3
from autotight_ros.geometry.stereo import project
from autotight_ros.kernels import range_consensus as _consensus
from autotight_ros.problems.wahba import condition_wahba, wahba_cost_matrix
from autotight_ros.sdp.conditioning import q_scale_of
from autotight_ros.sdp.confidence import linear_confidence_bounds
from autotight_ros.sdp.radius import rotation_radius_deg
from autotight_ros.types import Estimate, Pose, WahbaMeasurements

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
    "Confidence radius"). (inf, inf) when nothing can be proved.

    Three linear maps of ``d = x - x_hat`` are bounded (Corollary 2, multipliers of the
    redundancy family chosen for them): ``|dC|_F``, ``|dt|`` and the first-order position change
    ``C_hat^T dt + dC^T u``; since ``p = s C^T (u + t) + m_bar`` (u = the estimate's conditioned
    translation), ``|dp| <= s (|C_hat^T dt + dC^T u| + |dC|_F |dt|)``."""
    if est.pose is None:
        return math.inf, math.inf
    cm, cond = condition_wahba(meas)
    pose_c = cond.to_conditioned(est.pose)
    # shift the measured points so that the conditioned translation is 0 at the estimate
    points = cm.points + pose_c.t
    Q = wahba_cost_matrix(cm.landmarks, points, 0.5 * (cm.weights + np.swapaxes(cm.weights, 1, 2)))
    x = np.concatenate([pose_c.C.T.reshape(9), np.zeros(3), [1.0]])
    u = np.asarray(pose_c.t, dtype=float).reshape(3)
    maps = _wahba_maps(pose_c.C, u)
    try:
        bound = _wahba_norm_bound(Q)
        certifier = _wahba_certifier(estimator, meas)
        B = float(bound(float(x @ Q @ x) + delta))

        def fallback():
            return _certified_multipliers(certifier, Q, x, B)

        r_c, r_t, r_l = linear_confidence_bounds(
            certifier.constraints,
            Q,
            x,
            certifier.h_index,
            delta,
            B,
            maps,
            objective=np.vstack([maps[2], maps[0] * max(float(np.linalg.norm(u)), 1.0)]),
            fallback=fallback,
        )
    except (np.linalg.LinAlgError, ValueError, ArithmeticError):
        return math.inf, math.inf
    return cond.scale * (r_l + r_c * r_t), rotation_radius_deg(r_c)


def _wahba_maps(C: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(E_C, E_t, L) over x = [vec(C) (columns), t, h]: ``E_C d = vec(dC)``, ``E_t d = dt``,
    ``L d = C^T dt + dC^T u`` (the first-order change of ``C^T (u + t)``)."""
    eye = np.eye(13)
    L = np.zeros((3, 13))
    for j in range(3):
        L[j, 3 * j : 3 * j + 3] = u  # (dC^T u)_j = column j of dC . u
    L[:, 9:12] = np.asarray(C, dtype=float).T
    return eye[:9], eye[9:12], L


def _certified_multipliers(certifier, Q: np.ndarray, x: np.ndarray, B: float):
    """Conditioned multipliers (A0 first, as ``constraints.mats``) of a certificate of x, or
    None (the fallback of :func:`linear_confidence_bounds`: a second certificate, slow)."""
    cert = certifier.certify(Q, x, lambda: B, use_sdp=False, x_is_lift=True)
    if cert.inconsistent or cert.lam is None or not math.isfinite(cert.rho):
        return None
    cons = certifier.constraints
    lam = np.asarray(cert.lam, dtype=float).reshape(-1)
    return np.concatenate([[float(cert.rho)], lam[cons.kept]]) * cons.norms / q_scale_of(Q)


def decide(
    est: Estimate,
    max_pos_m: float,
    max_rot_deg: float,
    min_measurements: int = 1,
    max_pixel_lr: float = math.inf,
    max_error_m: float = math.inf,
    error_sigmas: float = 5.0,
    twin_covered: bool = False,
) -> Estimate:
    """Set ``est.confident`` from its confidence radius and the limits, from the number of
    measurements (fewer than ``min_measurements`` are never confident) and, for stereo, from the
    pixel likelihood ratio ``est.pixel_lr`` (pixel cost at the estimate minus that at the
    pixel-space optimum; above ``max_pixel_lr`` the pixels prefer another pose: not confident)
    and ``est.pixel_twin_lr`` (a second, distinct pixel-space minimum within ``max_pixel_lr`` of
    the best: the data admit two poses, not confident unless ``twin_covered``: the published
    covariance was widened to hold the twin and the error bound below is finite);
    with a finite ``max_error_m``, ``error_sigmas`` published position sigmas along the
    covariance's widest axis must lie within it (:func:`position_error_bound`), so that a
    trusted pose more than ``max_error_m`` off is also more than ``error_sigmas`` sigmas off;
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
    covered = twin_covered and math.isfinite(max_error_m)
    if math.isfinite(max_pixel_lr) and est.pixel_twin_lr <= max_pixel_lr and not covered:
        over.append(
            f"a second pixel-space minimum (planar twin) within {est.pixel_twin_lr:.3g} "
            f"<= {max_pixel_lr:.3g} of the best"
        )
    if math.isfinite(max_error_m):
        bound = position_error_bound(est.covariance, error_sigmas)
        if not bound <= max_error_m:
            over.append(
                f"{PRECISION_NOTE}: {error_sigmas:g} position sigmas = {bound:.3g} m > "
                f"max_position_error_m {max_error_m:g} m"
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


PRECISION_NOTE = "position uncertainty above the error limit"


def position_error_bound(covariance: np.ndarray | None, sigmas: float) -> float:
    """``sigmas * sqrt(lambda_max(Sigma_pos))``: the position error at ``sigmas`` published
    standard deviations along the widest axis (inf without a usable covariance)."""
    if covariance is None:
        return math.inf
    P = np.asarray(covariance, dtype=float)[:3, :3]
    if not np.all(np.isfinite(P)):
        return math.inf
    lam = float(np.linalg.eigvalsh(0.5 * (P + P.T))[-1])
    return float(sigmas) * math.sqrt(lam) if lam >= 0 else math.inf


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


def distinct_fixes(X: np.ndarray, x: np.ndarray, covariance, far_m: float, level: float):
    """Which rows of ``X`` (M, 3) are another fix than ``x``: farther than ``far_m``, or outside
    the ``chi2(3)`` ellipse of ``covariance`` at ``level`` (when it is finite and invertible)."""
    d = X - x[None]
    distinct = np.linalg.norm(d, axis=1) > far_m
    if covariance is not None and np.all(np.isfinite(covariance)):
        try:
            m2 = np.einsum("ij,ji->i", d, np.linalg.solve(np.asarray(covariance, float), d.T))
            distinct |= m2 > chi2_bound(3, level)
        except np.linalg.LinAlgError:
            pass
    return distinct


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


def twin_difference(camera, landmarks, pixels, fit: Pose, pose: Pose) -> np.ndarray | None:
    """Chart difference from ``pose`` to the pixel-space minimum reached from the planar twin of
    ``fit`` (``pixel_consistency.twin_start``), or None when there is no twin start or fit."""
    start = pixel_consistency.twin_start(np.asarray(landmarks, float), fit.C, fit.position)
    if start is None:
        return None
    twin = pixel_consistency.refine(camera, landmarks, pixels, start)
    if twin.pose is None:
        return None
    return pixel_consistency.chart_difference(pose, twin.pose)


def _chart_pose(C: np.ndarray, p: np.ndarray, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(C exp(-psi^), p + dp) for the chart ``xi = [dp, psi]`` of ``Estimate.covariance``."""
    return C @ exp_so3(-np.asarray(xi[3:], float)), p + np.asarray(xi[:3], float)


def _pixels(camera, m: np.ndarray, C: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Eq 38 pixels (N, 4) of world landmarks ``m`` seen from camera position p, rotation C."""
    return project(camera, (m - p) @ C.T)


#: central-difference step of the pose Jacobian [m, rad]
JACOBIAN_STEP = 1e-6


def calibration_terms(
    camera, landmarks, pixels, fit: Pose, sigmas: tuple[float, float, float]
) -> tuple[np.ndarray, float] | None:
    """First-order effect of a declared calibration uncertainty at the pixel fit ``fit``.

    ``sigmas`` = (focal length fu = fv [px], principal point cu, cv [px], baseline [m]), 1 sigma.
    With h(xi, theta) the eq 38 pixels, J_x = dh/dxi (chart of ``Estimate.covariance``), J_t =
    dh/dtheta, W = Sigma_p^-1 per landmark and I = J_x^T W J_x:

    - covariance term ``G S_t G^T``, G = I^-1 J_x^T W J_t: how far the pixel-space optimum
      moves for a calibration error theta ~ N(0, S_t);
    - the pixel cost with theta as a nuisance parameter of prior S_t,
      ``min_{xi, theta} |r - J_x xi - J_t theta|_W^2 + theta^T S_t^-1 theta``, is the cost at the
      fit minus ``b^T M^-1 b`` (b = J_t^T W r, M = J_t^T W J_t - J_t^T W J_x I^-1 J_x^T W J_t +
      S_t^-1; r the residual at the fit, J_x^T W r = 0): returned as the chi-square reduction.

    None when nothing is declared or the information is singular."""
    s_f, s_c, s_b = (float(v) for v in sigmas)
    sig = np.array([s_f, s_c, s_c, s_b])
    use = sig > 0
    if not use.any():
        return None
    m = np.asarray(landmarks, float).reshape(-1, 3)
    px = np.asarray(pixels, float).reshape(-1, 4)
    C, p = fit.C, fit.position
    q = (m - p) @ C.T
    x, y, z = q[:, 0], q[:, 1], q[:, 2]
    if not np.all(z > 0):
        return None
    # dh/dtheta per landmark, theta = [f, cu, cv, b]: h = [fu x/z + cu, fv y/z + cv,
    # fu (x - b)/z + cu, fv y/z + cv]
    Jt = np.zeros((len(m), 4, 4))
    Jt[:, 0, 0], Jt[:, 1, 0], Jt[:, 2, 0], Jt[:, 3, 0] = (
        x / z,
        y / z,
        (x - camera.baseline) / z,
        y / z,
    )
    Jt[:, 0, 1] = Jt[:, 2, 1] = 1.0
    Jt[:, 1, 2] = Jt[:, 3, 2] = 1.0
    Jt[:, 2, 3] = -camera.fu / z
    Jt = Jt.reshape(-1, 4)[:, use]
    Jx = np.zeros((4 * len(m), 6))
    for i in range(6):
        e = np.zeros(6)
        e[i] = JACOBIAN_STEP
        hp = _pixels(camera, m, *_chart_pose(C, p, e)).reshape(-1)
        hm = _pixels(camera, m, *_chart_pose(C, p, -e)).reshape(-1)
        Jx[:, i] = (hp - hm) / (2.0 * JACOBIAN_STEP)
    W = np.kron(np.eye(len(m)), pixel_consistency.pixel_information(camera))
    r = (px - _pixels(camera, m, C, p)).reshape(-1)
    if not (np.all(np.isfinite(Jx)) and np.all(np.isfinite(r))):
        return None
    info = Jx.T @ W @ Jx
    try:
        Iinv = np.linalg.inv(info)
    except np.linalg.LinAlgError:
        return None
    B = Jx.T @ W @ Jt
    G = Iinv @ B
    St = np.diag(sig[use] ** 2)
    cov = G @ St @ G.T
    b = Jt.T @ W @ r - B.T @ Iinv @ (Jx.T @ W @ r)
    M = Jt.T @ W @ Jt - B.T @ G + np.diag(1.0 / sig[use] ** 2)
    try:
        drop = float(b @ np.linalg.solve(M, b))
    except np.linalg.LinAlgError:
        return None
    return 0.5 * (cov + cov.T), max(drop, 0.0)


def calibration_widened(
    pos_m: float, rot_deg: float, calib_cov: np.ndarray, delta: float
) -> tuple[float, float]:
    """Confidence radii widened by a declared calibration uncertainty: the region of poses within
    ``delta`` for some calibration theta with ``theta^T S_t^-1 theta <= delta`` is, to first order,
    the region at the nominal calibration moved by ``G theta`` (:func:`calibration_terms`), so each
    radius grows by ``sqrt(delta lambda_max(G S_t G^T))`` of its block (position [m], rotation).
    First order in theta: this term is not part of the certified bound (docs/trust.md)."""
    P = 0.5 * (calib_cov + calib_cov.T)
    grow_p = math.sqrt(max(delta * float(np.linalg.eigvalsh(P[:3, :3])[-1]), 0.0))
    grow_r = math.degrees(math.sqrt(max(delta * float(np.linalg.eigvalsh(P[3:, 3:])[-1]), 0.0)))
    return pos_m + grow_p, min(rot_deg + grow_r, 180.0)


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
    twin_covered = False
    ids = np.asarray(ids).reshape(-1)
    px = np.asarray(pixels, dtype=float).reshape(-1, 4)
    landmarks, known = localizer.map_lookup(ids)  # the front end's lookup of this frame
    use = known & np.all(np.isfinite(px), axis=1)
    if len(outlier_ids):
        use &= ~np.isin(ids, np.asarray(outlier_ids))
    if use.all():  # the usual frame: no copies
        lm_use, px_use = landmarks, px
    else:
        lm_use, px_use = landmarks[use], px[use]
    bound = chi2_bound(max(4 * len(lm_use) - 6, 0), config.consistency_level)
    lr_bound = confidence_delta(config.consistency_level, POSE_PARAMETERS)
    fit = pixel_consistency.refine(
        camera, lm_use, px_use, est.pose, restart_above=bound, delta=lr_bound
    )
    calib = None
    calib_sigmas = (
        config.calib_sigma_focal_px,
        config.calib_sigma_principal_px,
        config.calib_sigma_baseline_m,
    )
    if fit.pose is None:
        est.chi2_dof = fit.dof
        est.chi2, est.consistent = math.inf, False
        est.chi2_bound = chi2_bound(fit.dof, config.consistency_level)
        note = f"inconsistent with the noise model ({fit.reason})"
        est.reason = f"{est.reason}; {note}" if est.reason else note
    else:
        if any(float(v) > 0 for v in calib_sigmas):  # else calibration_terms is None
            calib = calibration_terms(camera, lm_use, px_use, fit.pose, calib_sigmas)
        apply_test(est, fit.chi2 - (calib[1] if calib else 0.0), fit.dof, config.consistency_level)
        est.pixel_lr = float(max(fit.likelihood_ratio, 0.0))
        est.pixel_twin_lr = float(fit.twin_lr)
        P = fit.covariance_fit
        if P is not None and math.isfinite(fit.chi2_at_estimate):
            D = pixel_consistency.chart_difference(fit.pose, est.pose)
            est.covariance = P + np.outer(D, D)
            if calib is not None:
                est.covariance = est.covariance + calib[0]
            if est.pixel_twin_lr <= lr_bound and math.isfinite(config.max_position_error_m):
                # a second pose explains the pixels about as well: the covariance must hold it
                Dt = twin_difference(camera, lm_use, px_use, fit.pose, est.pose)
                if Dt is not None:
                    est.covariance = est.covariance + np.outer(Dt, Dt)
                    twin_covered = True
    est.gap_rel_cost = gap_rel_cost(est.cost, est.dual_cost)
    gated = math.isfinite(config.conf_radius_max_pos_m) or math.isfinite(
        config.conf_radius_max_rot_deg
    )
    if est.certified and (gated or config.always_conf_radius):
        # computed when a limit uses it or when asked (docs/trust.md: its cost per pose)
        delta = confidence_delta(config.consistency_level, POSE_PARAMETERS)
        est.conf_radius_pos_m, est.conf_radius_rot_deg = wahba_confidence_radius(
            localizer.estimator, meas, est, delta
        )
        if calib is not None:
            est.conf_radius_pos_m, est.conf_radius_rot_deg = calibration_widened(
                est.conf_radius_pos_m, est.conf_radius_rot_deg, calib[0], delta
            )
    return decide(
        est,
        config.conf_radius_max_pos_m,
        config.conf_radius_max_rot_deg,
        config.min_trusted_measurements,
        max_pixel_lr=lr_bound,
        max_error_m=config.max_position_error_m,
        error_sigmas=config.error_bound_sigmas,
        twin_covered=twin_covered,
    )


#: reason of a range fix that another subset of the ranges explains elsewhere
SUBSET_AMBIGUITY_NOTE = "ambiguous: another subset of the ranges is consistent elsewhere"


def range_subset_alternative(
    anchors: np.ndarray,
    ranges: np.ndarray,
    sigmas: np.ndarray,
    position: np.ndarray,
    covariance: np.ndarray | None,
    rejected: np.ndarray,
    max_rejected: int,
    min_kept: int,
    level: float,
    far_m: float,
    max_subsets: int = 2000,
    max_cost_excess: float = math.inf,
) -> tuple[list[int], np.ndarray] | None:
    """(rejected rows, position) of another explanation of the ranges, or None.

    Candidates: every way of leaving out up to ``max_rejected`` ranges, keeping at least
    ``min_kept`` (fewer left out where that would be more than ``max_subsets`` subsets), whose least-squares fix passes the chi-square test at ``level`` and is distinct
    from ``position``: more than ``far_m`` away or outside its ``chi2.ppf(level, 3)`` ellipse
    (``covariance``, the published one of the fix). One is an explanation *about as good* as the fix (which left out the rows
    ``rejected``, bool mask) when it leaves out no more ranges, or when its truncated
    least-squares cost (paper 000 eq 36: inlier chi-square + cbar^2 per left-out range, cbar^2 the
    chi-square(1) quantile at 0.99) is at most the fix's; and in any case a cost at most the
    fix's + ``max_cost_excess`` (default inf: no such bound).

    Unlike the consensus search it does not ask that a left-out range be too long (non line of
    sight): a swapped or moved anchor gives one range too short and one too long, and the subset
    without both is then a consistent explanation some distance from a fix that kept the short
    one. Fits: the compiled batched trilateration + Levenberg-Marquardt of the consensus
    (``kernels.range_consensus.fit_masks``), started at the subset's own trilateration and at
    ``position``."""
    A = np.ascontiguousarray(anchors, dtype=float).reshape(-1, 3)
    r = np.ascontiguousarray(ranges, dtype=float).reshape(-1)
    s = np.ascontiguousarray(sigmas, dtype=float).reshape(-1)
    n = len(r)
    x = np.asarray(position, dtype=float).reshape(3)
    out = np.asarray(rejected, dtype=bool).reshape(n)
    kmax = min(int(max_rejected), n - int(min_kept))
    while kmax > 1 and sum(math.comb(n, k) for k in range(1, kmax + 1)) > max_subsets:
        kmax -= 1  # bounded work: fewer left-out ranges where the subsets would be too many
    if kmax < 1 or not np.all(np.isfinite(x)):
        return None
    M = _subset_masks(n, kmax)
    M = np.ascontiguousarray(M[np.any(M != ~out[None, :], axis=1)])
    if not len(M):
        return None
    X, chi2, _ = _consensus.fit_masks(A, r, s, M, x, True, 8)
    kept = M.sum(axis=1)
    bounds = {int(c): chi2_bound(int(c) - 3, level) for c in np.unique(kept)}
    bound = np.array([bounds[int(c)] for c in kept])
    distinct = distinct_fixes(X, x, covariance, far_m, level)
    cb = chi2_bound(1, TLS_GATE_LEVEL)
    e = (r - np.linalg.norm(A - x[None], axis=1)) / s
    cost_fix = float(np.sum(e[~out] ** 2)) + cb * int(out.sum())
    cost = chi2 + cb * (n - kept)
    good = (n - kept <= int(out.sum())) | (cost <= cost_fix)
    good &= cost <= cost_fix + max_cost_excess
    hit = np.flatnonzero(distinct & good & (chi2 <= bound) & np.all(np.isfinite(X), axis=1))
    if not len(hit):
        return None
    best = int(hit[np.argmin(cost[hit])])
    return [int(i) for i in np.flatnonzero(~M[best])], X[best]


@functools.lru_cache(maxsize=64)
def _subset_masks(n: int, kmax: int) -> np.ndarray:
    """Read-only (M, n) keep-masks of every way of leaving out 1..kmax of n rows."""
    drops = [c for k in range(1, kmax + 1) for c in itertools.combinations(range(n), k)]
    rows = np.repeat(np.arange(len(drops)), [len(c) for c in drops])
    cols = np.fromiter((i for c in drops for i in c), dtype=np.intp)
    masks = np.ones((len(drops), n), dtype=bool)
    masks[rows, cols] = False
    masks.setflags(write=False)
    return masks


#: one-range gate of the truncated least-squares cost (cbar^2 = its chi-square(1) quantile)
TLS_GATE_LEVEL = 0.99


def assess_range_subsets(
    est: Estimate, localizer, anchor_ids, ranges, sigmas, max_cost_excess: float = math.inf
) -> Estimate:
    """Another explanation of the window about as good (:func:`range_subset_alternative`,
    leaving out up to one range more than the fix did, at least 2): the covariance of a
    trusted fix is widened to hold it (``+ d d^T``, d the difference of the two positions, as for
    the stereo planar twin) and the fix stays trusted only when the 99 % ellipse of the widened
    covariance lies within ``max_error_m`` (the consensus' gate; without that gate: not
    trusted). The reason names the other subset. ``localizer``: a ``RobustRangeLocalizer``; it
    calls this when its estimator configuration has ``range_subset_check`` (default off)."""
    if not est.trusted or sigmas is None or est.position is None:
        return est
    try:
        ids = np.asarray(anchor_ids).reshape(-1).astype(np.int64)
        r = np.asarray(ranges, dtype=float).reshape(-1)
        s = np.asarray(sigmas, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return est
    if not len(ids) == len(r) == len(s):
        return est
    A, known = localizer.map.lookup(ids)
    keep = known & np.isfinite(r) & (r > 0) & np.isfinite(s) & (s > 0)
    _, first = np.unique(ids, return_index=True)
    keep &= np.isin(np.arange(len(ids)), first)
    ids, A, r, s = ids[keep], np.asarray(A, float)[keep], r[keep], s[keep]
    rejected = np.isin(ids, np.asarray(est.outlier_ids or [], dtype=np.int64))
    kmax = max(2, int(rejected.sum()) + 1)
    other = range_subset_alternative(
        A,
        r,
        s,
        est.position,
        est.covariance,
        rejected,
        kmax,
        4,
        localizer.level,
        float(localizer.config.unique_m),
        int(localizer.config.max_subsets),
        max_cost_excess,
    )
    if other is None:
        return est
    rows, x2 = other
    d = np.asarray(x2, float) - np.asarray(est.position, float).reshape(3)
    gone = ", ".join(str(int(ids[k])) for k in rows) or "none"
    what = (
        f"{SUBSET_AMBIGUITY_NOTE} (without anchors {gone}: {np.round(x2, 3).tolist()}, "
        f"{np.linalg.norm(d):.2f} m away)"
    )
    limit = float(localizer.config.max_error_m)
    if est.covariance is not None and limit > 0.0:
        est.covariance = np.asarray(est.covariance, float) + np.outer(d, d)
        semi = math.sqrt(ELLIPSE_99_3 * float(np.linalg.eigvalsh(est.covariance)[-1]))
        if semi <= limit:
            note = f"{what}: covariance widened to hold it"
        else:
            est.confident = False
            note = (
                f"{what}: the 99 % ellipse of the covariance widened to hold it reaches "
                f"{semi:.2f} m > max_error_m {limit:g} m; not trusted"
            )
    else:
        est.confident = False
        note = f"{what}; not trusted"
    est.reason = f"{est.reason}; {note}" if est.reason else note
    return est


#: chi2(3) 0.99 quantile: the 99 % position ellipse of ``max_error_m``
ELLIPSE_99_3 = 11.344866730144373
