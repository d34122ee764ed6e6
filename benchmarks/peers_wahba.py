"""Peer solvers for one stereo Wahba pose; each ``make_*`` returns ``solve(StereoInstance) -> Pose``.

Uncertified peers fit the pose only; the CVXPY peers solve the same tightened SDP as ours
(``WahbaLifter`` with the eq 25 constraints), the way the reference implementations do. ``Unavailable`` says why a peer
cannot run here (its library is missing), so the report can name the reason.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from autotight_ros.problems.wahba import WahbaLifter
from autotight_ros.sdp.settings import SdpSettings
from autotight_ros.types import Pose, WahbaMeasurements

from .instances import StereoInstance

Solver = Callable[[StereoInstance], Pose]


class Unavailable(RuntimeError):
    """A solver cannot run in this environment; the message is the reason."""


def _project_svd_closed_form() -> Callable[[WahbaMeasurements], Pose]:
    try:
        from autotight_ros.local.wahba_gn import svd_closed_form
    except ImportError as exc:
        raise Unavailable(f"autotight_ros.local.wahba_gn.svd_closed_form not importable: {exc}")
    return svd_closed_form


def make_svd_closed_form() -> Solver:
    """Scalar-weighted closed form (Horn / Umeyama; the project's implementation)."""
    svd = _project_svd_closed_form()
    return lambda inst: svd(inst.meas)


def make_gtsam_lm() -> Solver:
    """gtsam LM over Pose3 with built-in ``KnownLandmarkFactorPose3`` factors.

    The factor's error is ``pose.transformTo(m_k) - m~_k = C m_k - t - m~_k`` (i.e. -e_k of paper
    001 eq 18) and each carries the full-covariance model ``noiseModel.Gaussian.Information(W_k)``,
    so LM minimizes exactly the matrix-weighted cost; all residuals and Jacobians run in C++
    (no Python callback, unlike ``CustomFactor``). Initial guess: the scalar-weighted closed form,
    inside the timed region (a user has no better guess). LM parameters are gtsam defaults.
    """
    try:
        import gtsam
    except ImportError as exc:
        raise Unavailable(f"gtsam not importable: {exc}")
    svd = _project_svd_closed_form()
    params = gtsam.LevenbergMarquardtParams()

    def solve(inst: StereoInstance) -> Pose:
        meas = inst.meas
        init = svd(meas)
        graph = gtsam.NonlinearFactorGraph()
        for m, p, W in zip(meas.landmarks, meas.points, meas.weights):
            graph.add(gtsam.KnownLandmarkFactorPose3(0, m, p, gtsam.noiseModel.Gaussian.Information(W)))
        values = gtsam.Values()
        values.insert(0, gtsam.Pose3(gtsam.Rot3(init.C.T), init.C.T @ init.t))
        result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
        T = result.atPose3(0)
        C = T.rotation().matrix().T
        return Pose(C=C, t=C @ T.translation())

    return solve


def make_opencv_sqpnp() -> Solver:
    """``cv2.solvePnP(..., SOLVEPNP_SQPNP)`` on the left-image pixels (global PnP, uncertified)."""
    try:
        import cv2
    except ImportError as exc:
        raise Unavailable(f"opencv not importable: {exc}")

    def solve(inst: StereoInstance) -> Pose:
        cam = inst.camera
        K = np.array([[cam.fu, 0.0, cam.cu], [0.0, cam.fv, cam.cv], [0.0, 0.0, 1.0]])
        ok, rvec, tvec = cv2.solvePnP(inst.meas.landmarks, inst.pixels[:, :2].copy(), K, None,
                                      flags=cv2.SOLVEPNP_SQPNP)
        if not ok:
            raise RuntimeError("solvePnP SQPNP failed")
        C, _ = cv2.Rodrigues(rvec)
        return Pose(C=C, t=-tvec.ravel())  # p_cam = C m + tvec = C m - t

    return solve


def _cvxpy():
    try:
        import cvxpy as cp
    except ImportError as exc:
        raise Unavailable(f"cvxpy not importable: {exc}")
    if "CLARABEL" not in cp.installed_solvers():
        raise Unavailable("cvxpy has no Clarabel solver")
    return cp


def _clarabel_options() -> dict:
    """The same interior-point tolerances as our SDP paths (``SdpSettings``), so the SDP peers
    stop at the accuracy ours does (Clarabel's 1e-8 defaults leave up to 1e-2 excess cost)."""
    s = SdpSettings()
    return {"tol_gap_abs": s.tol_gap_abs, "tol_gap_rel": s.tol_gap_rel, "tol_feas": s.tol_feas,
            "max_iter": s.max_iter}


def _tightened_constraints() -> tuple[WahbaLifter, list[np.ndarray], list[float]]:
    """A0 (h^2 = 1), the primary set and paper 001 eq 25, linearly independent (21 in all)."""
    lifter = WahbaLifter()
    mats = [lifter.get_A0()] + lifter.get_A_primary() + lifter.analytic_redundant_constraints(
        independent=True)
    return lifter, [m.toarray() for m in mats], [1.0] + [0.0] * (len(mats) - 1)


def _normalized_Q(lifter: WahbaLifter, meas: WahbaMeasurements) -> np.ndarray:
    """Q / ||Q||_F (same minimizer). Unscaled, Clarabel calls most 20-landmark stereo solves
    'optimal_inaccurate' (the W_k span ~3 decades) and fails some outright."""
    Q = lifter.get_Q(meas)
    return Q / np.linalg.norm(Q)


def _pose_from_X(lifter: WahbaLifter, X: np.ndarray) -> Pose:
    """Round the SDP solution: homogenizing column of X, rotation projected onto SO(3)."""
    return lifter.theta_from_x(X[:, lifter.h_index])


def make_cvxpy_rebuild() -> Solver:
    """New CVXPY problem per pose (one ``trace(A_i X) == b_i`` per constraint), Clarabel."""
    cp = _cvxpy()
    lifter, As, bs = _tightened_constraints()
    n = lifter.dim
    options = _clarabel_options()

    def solve(inst: StereoInstance) -> Pose:
        Q = _normalized_Q(lifter, inst.meas)
        X = cp.Variable((n, n), PSD=True)
        cons = [cp.trace(A @ X) == b for A, b in zip(As, bs)]
        prob = cp.Problem(cp.Minimize(cp.trace(Q @ X)), cons)
        prob.solve(solver=cp.CLARABEL, **options)
        if X.value is None or prob.status not in ("optimal", "optimal_inaccurate"):
            raise RuntimeError(f"cvxpy status {prob.status}")
        return _pose_from_X(lifter, X.value)

    return solve


def make_cvxpy_param() -> Solver:
    """CVXPY problem built once with a ``Parameter`` Q (DPP: later solves skip canonicalization)."""
    cp = _cvxpy()
    lifter, As, bs = _tightened_constraints()
    n = lifter.dim
    options = _clarabel_options()
    X = cp.Variable((n, n), PSD=True)
    Q = cp.Parameter((n, n), symmetric=True)
    prob = cp.Problem(cp.Minimize(cp.trace(Q @ X)),
                      [cp.trace(A @ X) == b for A, b in zip(As, bs)])

    def solve(inst: StereoInstance) -> Pose:
        Q.value = _normalized_Q(lifter, inst.meas)
        prob.solve(solver=cp.CLARABEL, **options)
        if X.value is None or prob.status not in ("optimal", "optimal_inaccurate"):
            raise RuntimeError(f"cvxpy status {prob.status}")
        return _pose_from_X(lifter, X.value)

    return solve


PEERS: dict[str, Callable[[], Solver]] = {
    "cvxpy_rebuild": make_cvxpy_rebuild,
    "cvxpy_param": make_cvxpy_param,
    "gtsam_lm": make_gtsam_lm,
    "svd_closed_form": make_svd_closed_form,
    "opencv_sqpnp": make_opencv_sqpnp,
}
