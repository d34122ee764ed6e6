"""Pixel-space consistency of a stereo pose (paper 001 appendix E, eq 38).

The triangulated-point residual of the Wahba cost (eqs 39-44) uses a first-order covariance
linearised at the *measured* disparity; at small disparity against the pixel noise it is neither
chi-square distributed nor a faithful information. Here the pose is judged on the pixels
themselves: each landmark is projected into the left and right image (eq 38) and compared with
its four measured pixels under the calibrated pixel covariance ``Sigma_p`` (variances
``sigma_u^2, sigma_v^2`` per image, left/right correlation ``pixel_correlation``).

- :func:`refine`: Gauss-Newton on ``sum_k r_k^T Sigma_p^-1 r_k`` from the certified pose (the
  pixel-space maximum-likelihood pose near it) and its information ``J^T Sigma_p^-1 J``.
- The consistency statistic is that cost at the refined pose; under the model it is
  chi-square with ``4N - 6`` degrees of freedom (N landmarks, 4 pixels each, 6 pose parameters).
- The certified pose must explain the pixels as well: its Mahalanobis distance to the refined
  pose under the pixel information, ``d^2 = e^T (J^T Sigma_p^-1 J) e``, is tested against
  chi-square(6) at the same level (a pose the triangulated cost prefers but the pixels do not,
  e.g. far landmarks, fails here).
- The covariance published with the pose is ``(J^T Sigma_p^-1 J)^-1`` at the certified pose
  (the pixel-space Fisher information, paper 001 Lemma 1 with the eq 38 measurement model).

Perturbation chart as ``Estimate.covariance``: ``[delta p (world, m), psi (world, rad)]`` with
``C = C_bar exp(-psi^)`` and camera position ``p = p_bar + delta p``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from autotight_ros.geometry.so3 import log_so3
from autotight_ros.kernels import pixel_refine as _kernel
from autotight_ros.types import Pose, StereoCamera

#: Gauss-Newton iterations and the step size [chart units] below which it stops
MAX_ITERATIONS = 20
STEP_TOL = 1e-10
#: ... or when an iteration lowers the cost by less than this (relative; the statistic is then
#: exact to that precision)
COST_RTOL = 1e-10
BEHIND_REASON = "a landmark lies behind the camera at the certified pose"


@dataclass
class PixelFit:
    """Pixel-space fit of one frame (see module docstring)."""

    pose: Pose | None  # refined (pixel maximum-likelihood) pose
    chi2: float  # pixel cost at the refined pose
    chi2_at_estimate: float  # pixel cost at the given pose
    distance2: float  # d^2 of the given pose from the refined one (pixel information)
    information: np.ndarray | None  # J^T Sigma_p^-1 J (6x6) at the given pose
    dof: int
    reason: str = ""
    information_fit: np.ndarray | None = None  # J^T Sigma_p^-1 J (6x6) at the refined pose
    restarted: bool = False  # the refined pose comes from the disparity-free start
    #: pixel cost of a second, distinct minimum (the planar twin, :func:`twin_start`); inf: none
    second_chi2: float = math.inf
    #: covariance at the refined pose, widened where the cost is flatter than its information
    #: (:func:`secant_covariance`); None when not formed
    covariance_fit: np.ndarray | None = None

    @property
    def twin_lr(self) -> float:
        """Pixel cost of the second minimum minus the best (inf: no second minimum found)."""
        return self.second_chi2 - self.chi2

    @property
    def likelihood_ratio(self) -> float:
        """Pixel cost at the given pose minus that at the refined pose (>= 0 up to round-off):
        under the model, chi-square(6) for the true pose (likelihood-ratio test)."""
        return self.chi2_at_estimate - self.chi2


def pixel_covariance(camera: StereoCamera) -> np.ndarray:
    """Sigma_p (4x4) of ``[u_l, v_l, u_r, v_r]``: eq 38's diagonal with the left/right
    correlation ``rho`` of u (cov(u_l, u_r) = rho sigma_u^2, the package's ``pixel_correlation``,
    geometry/stereo.py); v_l and v_r independent."""
    su2, sv2 = camera.sigma_u**2, camera.sigma_v**2
    rho = float(getattr(camera, "pixel_correlation", 0.0))
    return np.array(
        [
            [su2, 0.0, rho * su2, 0.0],
            [0.0, sv2, 0.0, 0.0],
            [rho * su2, 0.0, su2, 0.0],
            [0.0, 0.0, 0.0, sv2],
        ]
    )


def pixel_information(camera: StereoCamera) -> np.ndarray:
    """Sigma_p^-1 of :func:`pixel_covariance` in closed form (the u block is 2x2, v diagonal);
    a fresh copy of :func:`_pixel_information` (kept per noise model)."""
    rho = float(getattr(camera, "pixel_correlation", 0.0))
    return _pixel_information(float(camera.sigma_u), float(camera.sigma_v), rho).copy()


@functools.lru_cache(maxsize=64)
def _pixel_information(sigma_u: float, sigma_v: float, rho: float) -> np.ndarray:
    """:func:`pixel_information` of one noise model, built once (read by the kernels only: the
    callers in this module never write to it)."""
    su2, sv2 = sigma_u**2, sigma_v**2
    a = 1.0 / (su2 * (1.0 - rho * rho))
    return np.array(
        [
            [a, 0.0, -rho * a, 0.0],
            [0.0, 1.0 / sv2, 0.0, 0.0],
            [-rho * a, 0.0, a, 0.0],
            [0.0, 0.0, 0.0, 1.0 / sv2],
        ]
    )


def _information_of(camera: StereoCamera) -> np.ndarray:
    """The shared Sigma_p^-1 of ``camera``'s noise model (not to be written to)."""
    rho = float(getattr(camera, "pixel_correlation", 0.0))
    return _pixel_information(float(camera.sigma_u), float(camera.sigma_v), rho)


def _camera_args(camera: StereoCamera) -> tuple[float, float, float, float, float]:
    return (
        float(camera.fu),
        float(camera.fv),
        float(camera.cu),
        float(camera.cv),
        float(camera.baseline),
    )


def _fit_from(camera, m, px, C0, p0, info_p, max_iterations):
    """One compiled Gauss-Newton run (``kernels.pixel_refine.refine``) from ``(C0, p0)``."""
    return _kernel.refine(
        m,
        px,
        np.ascontiguousarray(C0, dtype=float),
        np.ascontiguousarray(p0, dtype=float),
        *_camera_args(camera),
        info_p,
        int(max_iterations),
        STEP_TOL,
        COST_RTOL,
    )


def pnp_start(camera: StereoCamera, landmarks, pixels) -> Pose | None:
    """A start that does not use the disparity: SQPnP (OpenCV) on the left-image pixels
    (the bearing of each landmark), or None when it fails (fewer than 3 landmarks, degenerate)."""
    import cv2

    m = np.asarray(landmarks, dtype=float).reshape(-1, 3)
    uv = np.ascontiguousarray(np.asarray(pixels, dtype=float).reshape(-1, 4)[:, :2])
    if len(m) < 3:
        return None
    K = np.array([[camera.fu, 0.0, camera.cu], [0.0, camera.fv, camera.cv], [0.0, 0.0, 1.0]])
    try:
        ok, rvec, tvec = cv2.solvePnP(m, uv, K, None, flags=cv2.SOLVEPNP_SQPNP)
    except cv2.error:
        return None
    if not ok or not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
        return None
    C = cv2.Rodrigues(rvec)[0]
    # OpenCV: x_cam = R m + tvec; here x_cam = C m - t
    return Pose(C=np.asarray(C, dtype=float), t=-np.asarray(tvec, dtype=float).reshape(3))


def refine(
    camera: StereoCamera,
    landmarks,
    pixels,
    pose: Pose,
    max_iterations: int = MAX_ITERATIONS,
    restart_above: float = math.inf,
    delta: float = 0.0,
) -> PixelFit:
    """Gauss-Newton in pixel space from ``pose`` with backtracking (module docstring), compiled
    (``kernels.pixel_refine``). Where that fit cannot start (a landmark behind the camera at
    ``pose``) or ends with a cost above ``restart_above`` (a local minimum or a far start), the fit
    is repeated from :func:`pnp_start` and the lower of the two minima is kept: the statistic is
    the pixel cost at the best minimum found, ``chi2_at_estimate`` the cost at ``pose``.

    With ``delta > 0`` (the likelihood-ratio threshold, ``chi2.ppf(level, 6)``) the fit is also
    repeated from the planar twin of the refined pose (:func:`twin_start`); a distinct minimum is
    reported in ``second_chi2`` (the lower one becomes the fit), and ``covariance_fit`` is
    widened along the directions where the cost at ``sqrt(delta)`` sigmas rises less than the
    information predicts (:func:`secant_covariance`).

    The usual case (no restart) is one compiled call (``kernels.pixel_refine.consistency_fit``),
    followed by the segment widening alone where the twin is near pi away; the others take the
    step-wise path (:func:`_refine_stepwise`), which gives the same fit."""
    m = np.ascontiguousarray(np.asarray(landmarks, dtype=float).reshape(-1, 3))
    px = np.ascontiguousarray(np.asarray(pixels, dtype=float).reshape(-1, 4))
    info_p = _information_of(camera)
    C0 = np.ascontiguousarray(pose.C, dtype=float)
    p0 = np.ascontiguousarray(pose.position, dtype=float)
    code, C, p, f, f0, d2, info0, info_fit, restarted, second, cov, has_cov, Ctw, ptw = (
        _kernel.consistency_fit(
            m,
            px,
            C0,
            p0,
            *_camera_args(camera),
            info_p,
            int(max_iterations),
            STEP_TOL,
            COST_RTOL,
            float(restart_above),
            float(delta),
            _SEGMENT_PROBES,
        )
    )
    if code == _kernel.FUSED_SEGMENT:
        # the twin lies near pi away: the step-wise path's last step only (same values)
        fit = Pose(C=C, t=C @ p)
        twin = Pose(C=Ctw, t=Ctw @ ptw)
        cov = segment_covariance(camera, m, px, fit, twin, f, info_p, cov, delta)
        dof = 4 * len(m) - 6
        if not math.isfinite(f0):
            return PixelFit(
                fit, f, math.inf, math.inf, None, dof, BEHIND_REASON, info_fit, True, second, cov
            )
        return PixelFit(
            fit, f, f0, float(d2), info0, dof, "", info_fit, bool(restarted), second, cov
        )
    if code != _kernel.FUSED_DONE:
        return _refine_stepwise(camera, m, px, pose, max_iterations, restart_above, delta)
    return PixelFit(
        Pose(C=C, t=C @ p),
        f,
        f0,
        float(d2),
        info0,
        4 * len(m) - 6,
        "",
        info_fit,
        bool(restarted),
        second,
        cov if has_cov else None,
    )


def _refine_stepwise(
    camera: StereoCamera,
    m: np.ndarray,
    px: np.ndarray,
    pose: Pose,
    max_iterations: int,
    restart_above: float,
    delta: float,
) -> PixelFit:
    """:func:`refine` one kernel call per step, with the restart from :func:`pnp_start`."""
    n = len(m)
    dof = 4 * n - 6
    info_p = pixel_information(camera)
    C, p, f, f0, info0, info_fit, status, _, d2 = _fit_from(
        camera, m, px, pose.C, pose.position, info_p, max_iterations
    )
    if status == _kernel.NON_FINITE:
        return PixelFit(None, math.inf, math.inf, math.inf, None, dof, "non-finite pixels")
    restarted = False
    if status == _kernel.BEHIND_CAMERA or not f <= restart_above:
        start = pnp_start(camera, m, px)
        if start is not None:
            C2, p2, f2, _, _, info2, status2, _, _ = _fit_from(
                camera, m, px, start.C, start.position, info_p, max_iterations
            )
            if status2 == _kernel.FITTED and (status != _kernel.FITTED or f2 < f):
                C, p, f, info_fit, restarted = C2, p2, f2, info2, True
                status = _kernel.FITTED
    if status != _kernel.FITTED:
        return PixelFit(
            None,
            math.inf,
            math.inf,
            math.inf,
            None,
            dof,
            "a landmark lies behind the camera at the estimated pose",
        )
    second = math.inf
    twin = None
    if delta > 0.0:
        twin = twin_start(m, C, p)
        if twin is not None:
            Ct, pt, ft, _, _, info_t, status_t, _, _ = _fit_from(
                camera, m, px, twin.C, twin.position, info_p, max_iterations
            )
            if (
                status_t == _kernel.FITTED
                and _kernel.chart_distance2(C, p, Ct, pt, info_fit) > delta
            ):
                if ft < f:
                    C, p, f, info_fit, ft = Ct, pt, ft, info_t, f
                    restarted = True
                second = ft
    fit = Pose(C=C, t=C @ p)
    cov_fit = covariance(info_fit)
    if delta > 0.0 and cov_fit is not None:
        cov_fit = secant_covariance(camera, m, px, C, p, info_p, cov_fit, math.sqrt(delta))
        if twin is not None:
            cov_fit = segment_covariance(camera, m, px, fit, twin, f, info_p, cov_fit, delta)
    if not math.isfinite(f0):
        # the estimate itself cannot be projected: it explains none of the pixels
        return PixelFit(
            fit, f, math.inf, math.inf, None, dof, BEHIND_REASON, info_fit, True, second, cov_fit
        )
    if restarted:
        d2 = _kernel.chart_distance2(pose.C, pose.position, C, p, info0)
    return PixelFit(fit, f, f0, float(d2), info0, dof, "", info_fit, restarted, second, cov_fit)


def _log(C: np.ndarray) -> np.ndarray:
    """Rotation vector of C (inverse Rodrigues; ``so3.log_so3`` near pi)."""
    c = max(-1.0, min(1.0, 0.5 * (float(np.trace(C)) - 1.0)))
    th = math.acos(c)
    if th > 3.0:
        return log_so3(C)
    w = np.array([C[2, 1] - C[1, 2], C[0, 2] - C[2, 0], C[1, 0] - C[0, 1]])
    return 0.5 * w * (1.0 if th < 1e-8 else th / math.sin(th))


def twin_start(landmarks: np.ndarray, C: np.ndarray, p: np.ndarray) -> Pose | None:
    """The planar twin of the pose (C, p) (``kernels.pixel_refine.twin_pose``): the landmarks'
    best-fit plane turned about its centroid so that its normal is mirrored about the line of
    sight to the centroid (the second pose a near-planar target admits, as IPPE's second
    solution); None for fewer than 3 landmarks, a centroid not in front of the camera or a plane
    facing the camera."""
    C2, p2, ok = _kernel.twin_pose(
        np.ascontiguousarray(landmarks, dtype=float),
        np.ascontiguousarray(C, dtype=float),
        np.ascontiguousarray(p, dtype=float),
    )
    return Pose(C=C2, t=C2 @ p2) if ok else None


def secant_covariance(camera, m, px, C, p, info_p, cov: np.ndarray, k: float) -> np.ndarray:
    """``cov`` widened along each of its principal directions v_i (std s_i) by
    ``1 / min(1, rho_i)``, rho_i = (mean cost rise at ``-/+ k s_i v_i``) / k^2 (1 for a
    quadratic cost: the Gaussian region of the information; below 1 the likelihood region is
    longer than the information says). Never narrowed."""
    w, V = np.linalg.eigh(0.5 * (cov + cov.T))
    w = np.maximum(w, 0.0)
    rho, _ = _kernel.secant_ratios(
        m, px, C, p, *_camera_args(camera), info_p, np.ascontiguousarray(V), np.sqrt(w), k
    )
    scale = 1.0 / np.clip(rho, 1e-6, 1.0)
    out = (V * (w * scale)) @ V.T
    return 0.5 * (out + out.T)


#: probes on the segment from the fit to its planar twin (fractions of the chart difference)
SEGMENT_PROBES = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
_SEGMENT_PROBES = np.asarray(SEGMENT_PROBES)


def segment_covariance(camera, m, px, fit: Pose, twin: Pose, f: float, info_p, cov, delta):
    """``cov`` widened so that no probe on the chart segment from ``fit`` to its planar twin
    whose cost rise is within ``delta`` lies outside the likelihood region it implies: for a
    probe d with cost rise c <= delta and Mahalanobis ``m = d^T cov^-1 d > c``, the rank-one
    update ``cov + a d d^T`` with ``a = (m / c - 1) / m`` gives ``d^T cov'^-1 d = c`` (the
    curved, flat valley of a small planar target, where the Gaussian region is too short)."""
    out = _kernel.segment_widen(
        m,
        px,
        np.ascontiguousarray(fit.C),
        fit.position,
        chart_difference(fit, twin),
        float(f),
        *_camera_args(camera),
        info_p,
        np.ascontiguousarray(cov),
        float(delta),
        np.asarray(SEGMENT_PROBES),
    )
    return 0.5 * (out + out.T)


def chart_difference(pose: Pose, other: Pose) -> np.ndarray:
    """[p_other - p, psi] with other.C = pose.C exp(-psi^) (the chart of the module docstring)."""
    psi = -_log(pose.C.T @ other.C)
    return np.concatenate([other.position - pose.position, psi])


def covariance(information: np.ndarray | None) -> np.ndarray | None:
    """(J^T Sigma_p^-1 J)^-1, or None when the information is not positive definite."""
    if information is None or not np.all(np.isfinite(information)):
        return None
    w, V = np.linalg.eigh(0.5 * (information + information.T))
    if not w[0] > 1e-12 * max(w[-1], 0.0) or not w[-1] > 0:
        return None
    cov = (V / w) @ V.T
    return 0.5 * (cov + cov.T)


#: default rectification limit: |v_l - v_r| above this many standard deviations of the
#: difference is refused (false refusal 6e-5 per keypoint under the model)
DEFAULT_RECTIFICATION_SIGMAS = 4.0
RECTIFICATION_REASON = "not rectified: |v_l - v_r| above the rectification limit"


def rectification_mask(camera: StereoCamera, pixels, max_sigmas: float) -> np.ndarray:
    """True for rows whose image rows agree:
    ``|v_l - v_r| <= max_sigmas * sigma_v sqrt(2)``
    (eq 38: both images see a rectified point on the same row; the difference of the two noisy
    rows has that std, :func:`pixel_covariance`). Rows with non-finite v are left to the
    triangulation's own test."""
    px = np.asarray(pixels, dtype=float)
    std = camera.sigma_v * math.sqrt(2.0)
    with np.errstate(invalid="ignore"):
        diff = np.abs(px[:, 1] - px[:, 3])
    return ~(diff > float(max_sigmas) * std)
