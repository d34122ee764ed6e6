"""Local solvers that need only the lifted cost matrix Q (the per-pose hot path).

Both problems have residuals that are *linear* in the lifted vector x, so the cost is ``x^T Q x``
and the Gauss-Newton normal equations are ``J^T J = L^T Q L`` and ``J^T e = L^T Q x``, with L the
Jacobian of x with respect to the local perturbation (paper 001 appendix B eq 35). After Q is
built (one O(N) product), every iteration is O(1) algebra on 13x13 (Wahba) or 5x5 (range-only z)
matrices, independent of the number of measurements.

- :func:`gauss_newton_wahba_q`: x = [vec(C), t, 1], left perturbation ``C = exp(phi^) C_bar``,
  ``t = t_bar + dt`` (as ``wahba_gn.gauss_newton_se3``), so ``d c_j / d phi = -c_j^``; Newton
  with the exact Hessian where it is positive definite, GN otherwise.
- :func:`levenberg_marquardt_range_q`: x = [1, theta, |theta|^2] (paper 000 eq 27), ``L = [0; I;
  2 theta^T]``; Newton where positive definite, else the damped GN step of
  ``range_gn.gauss_newton_range`` (same damping rule).

Both reach the minimisers of the residual-based solvers (tests compare them); they do not
validate their inputs (the estimators validate once per pose).

The cost is evaluated as ``x^T Q x``; near the optimum its round-off (~1e-16 ||Q|| |x|^2) can
exceed the decrease of a step, so a step is also accepted when it is below ``STEP_FLOOR``.
"""
from __future__ import annotations

import math

import numpy as np

from autotight_ros.kernels import COMPILED
from autotight_ros.linalg import lapack

if COMPILED:
    from autotight_ros.kernels.range_newton import levenberg_marquardt_range as _compiled_lm
    from autotight_ros.kernels.wahba_newton import gauss_newton_wahba as _compiled_newton

MAX_ITER = 50
TOL = 1e-10          # stop when |step| or the relative cost decrease is below this
STEP_FLOOR = 1e-9    # a step this small is round-off: accept it (no backtracking) and stop
MAX_BACKTRACK = 30
LM_INITIAL_DAMPING = 1e-3
NEWTON_STOP = 1e-4   # a full Newton step this small ends the iteration (next step ~ its square)
_ONE = np.ones(1)

# L(x) = (_WAHBA_L @ x).reshape(13, 6): rows 0..8 are -hat(c_j) (from vec(C) = x[:9]), rows 9..11
# the identity (from the homogenising entry x[12] = 1); column-major vec(C) as problems/wahba.py.
_WAHBA_L = np.zeros((13, 6, 13))
for _j in range(3):
    for _b in range(3):  # column b of -hat(c_j) is e_b x c_j, linear in c_j
        for _r in range(3):
            _WAHBA_L[3 * _j:3 * _j + 3, _b, 3 * _j + _r] = np.cross(np.eye(3)[_b], np.eye(3)[_r])
_WAHBA_L[9:12, 3:6, 12] = np.eye(3)
# [L | x] in one product: a 7th column that reproduces x, so that [L x]^T Q [L x] holds the
# GN matrix L^T Q L, the gradient L^T Q x and the cost x^T Q x at once
_WAHBA_LX = np.concatenate([_WAHBA_L, np.eye(13)[:, None, :]], axis=1).reshape(91, 13)
_WAHBA_L = _WAHBA_L.reshape(78, 13)
del _j, _b, _r


def wahba_chart_jacobian(x: np.ndarray) -> np.ndarray:
    """L = dx/d[phi, dt] (13x6) at x = [vec(C), t, 1] for the left perturbation."""
    return (_WAHBA_L @ x).reshape(13, 6)


def exp_so3_small(phi) -> np.ndarray:
    """exp(phi^) of one 3-vector by Rodrigues' formula, with scalar math (a profile showed the
    general ``geometry.so3.exp_so3`` through scipy's Rotation at 30-120 us per call)."""
    a0, a1, a2 = phi
    th2 = a0 * a0 + a1 * a1 + a2 * a2
    if th2 < 1e-12:  # series: sin(th)/th, (1 - cos th)/th^2 to O(th^4)
        A, B = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        A, B = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    # R = I + A K + B K^2, K = hat(phi), K^2 = phi phi^T - th2 I
    return np.array([
        [1.0 - B * (a1 * a1 + a2 * a2), B * a0 * a1 - A * a2, B * a0 * a2 + A * a1],
        [B * a0 * a1 + A * a2, 1.0 - B * (a0 * a0 + a2 * a2), B * a1 * a2 - A * a0],
        [B * a0 * a2 - A * a1, B * a1 * a2 + A * a0, 1.0 - B * (a0 * a0 + a1 * a1)],
    ])


def _wahba_x(C: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.concatenate((C.T.reshape(9), t, _ONE))


def _curvature(C: np.ndarray, r: np.ndarray) -> np.ndarray:
    """sym(M) - tr(M) I with M = C [r_1 r_2 r_3]^T: the phi-phi block that completes L^T Q L to
    the Hessian (half) of x^T Q x under the left perturbation."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = (C @ r[:9].reshape(3, 3)).tolist()
    tr = m00 + m11 + m22
    s01, s02, s12 = 0.5 * (m01 + m10), 0.5 * (m02 + m20), 0.5 * (m12 + m21)
    return np.array([[m00 - tr, s01, s02], [s01, m11 - tr, s12], [s02, s12, m22 - tr]])


def gauss_newton_wahba_q(Q: np.ndarray, C: np.ndarray, t: np.ndarray,
                         max_iter: int = MAX_ITER, tol: float = TOL):
    """:func:`gauss_newton_wahba_q_numpy` or, under the numba backend, its compiled twin
    ``kernels.wahba_newton.gauss_newton_wahba`` (same iteration and rules; it hands a singular
    GN matrix back, and the numpy version then runs from the start)."""
    if COMPILED:
        C, t, f, it, converged = _compiled_newton(
            np.ascontiguousarray(Q, dtype=float), np.ascontiguousarray(C, dtype=float),
            np.ascontiguousarray(t, dtype=float).reshape(3), max_iter, tol, NEWTON_STOP,
            STEP_FLOOR, MAX_BACKTRACK)
        if it >= 0:
            return C, t, float(f), int(it), bool(converged)
    return gauss_newton_wahba_q_numpy(Q, C, t, max_iter, tol)


def gauss_newton_wahba_q_numpy(Q: np.ndarray, C: np.ndarray, t: np.ndarray,
                               max_iter: int = MAX_ITER, tol: float = TOL):
    """Newton / Gauss-Newton for ``min x(C, t)^T Q x(C, t)`` on SE(3) (paper 001 Problem 18 in
    lifted form). Returns ``(C, t, cost, iterations, converged)``; the caller validates inputs.

    The GN matrix ``L^T Q L`` is completed to the exact Hessian by the curvature of the chart:
    with ``r = Q x`` split like vec(C) into r_1..r_3 and ``M = C [r_1 r_2 r_3]^T``, the phi-phi
    block gains ``sym(M) - tr(M) I`` (from ``d^2 c_j = 1/2 (E_a E_b + E_b E_a) c_j``). The Newton
    step is used where that Hessian is positive definite (Cholesky succeeds), else the GN step; a
    backtracking line search keeps every accepted step non-increasing. A Newton step below
    ``NEWTON_STOP`` is the last one (quadratic convergence: the next would be ~its square) and is
    taken without the line search; otherwise converged when a step or the relative decrease is
    below ``tol``. The cost of a trial point comes
    with its linearisation (one ``[L x]^T Q [L x]`` product), which the next iteration reuses.
    """
    C = np.asarray(C, dtype=float)
    t = np.asarray(t, dtype=float).reshape(3)
    x, F, QLx = _linearise(Q, C, t)
    f = float(F[6, 6])
    converged, it = False, 0
    for it in range(1, max_iter + 1):
        H = F[:6, :6]
        minus_g = -F[:6, 6]
        Hn = H.copy()
        Hn[:3, :3] += _curvature(C, QLx[:, 6])
        delta, newton = lapack.spd_solve(Hn, minus_g)
        if not newton:
            delta, ok = lapack.spd_solve(H, minus_g)
            if not ok:
                delta = np.linalg.lstsq(H, minus_g, rcond=None)[0]
        d = delta.tolist()
        size = math.sqrt(sum(v * v for v in d))
        if newton and size < NEWTON_STOP:
            # final Newton step (positive definite Hessian, quadratic convergence): taken without
            # the line search; the cost is its second-order prediction f + 2 g.delta + delta^T
            # Hn delta = f + g.delta (g, Hn are half the gradient and Hessian of x^T Q x)
            C = exp_so3_small(d[:3]) @ C
            t = t + delta[3:]
            f = f - float(minus_g @ delta)
            converged = True
            break
        step, accepted = 1.0, False
        for _ in range(MAX_BACKTRACK):
            C_new = exp_so3_small((step * d[0], step * d[1], step * d[2])) @ C
            t_new = t + step * delta[3:]
            x_new, F_new, QLx_new = _linearise(Q, C_new, t_new)
            f_new = float(F_new[6, 6])
            if f_new <= f or step * size < STEP_FLOOR:
                accepted = True
                break
            step *= 0.5
        if not accepted:  # no decrease along the search direction: at a minimum to precision
            converged = True
            break
        rel = (f - f_new) / max(abs(f), 1e-300)
        C, t, x, f, F, QLx = C_new, t_new, x_new, f_new, F_new, QLx_new
        if step * size < tol or rel < tol:
            converged = True
            break
    return C, t, f, it, converged


def _linearise(Q, C, t):
    """x, F = [L x]^T Q [L x] (7x7: GN matrix, gradient, cost) and Q [L x] at the pose (C, t)."""
    x = _wahba_x(C, t)
    LX = (_WAHBA_LX @ x).reshape(13, 7)
    QLx = Q @ LX
    return x, LX.T @ QLx, QLx


def range_x(theta: np.ndarray) -> np.ndarray:
    """x = [1, theta, |theta|^2] (paper 000 eq 27, blocks h, x_0, z_0)."""
    return np.concatenate((_ONE, theta, (float(theta @ theta),)))


def _linearise_range(Q, theta):
    """x, F = [L x]^T Q [L x] (4x4: GN matrix, gradient, cost) and Q x, with
    L = dx/dtheta = [0; I; 2 theta^T]."""
    LX = _RANGE_LX.copy()
    LX[4, :3] = 2.0 * theta
    LX[1:4, 3] = theta
    LX[4, 3] = float(theta @ theta)
    QLX = Q @ LX
    return LX[:, 3], LX.T @ QLX, QLX[:, 3]


_RANGE_LX = np.zeros((5, 4))
_RANGE_LX[1:4, :3] = np.eye(3)
_RANGE_LX[0, 3] = 1.0
_DIAG3 = np.arange(3)


def levenberg_marquardt_range_q(Q: np.ndarray, theta, max_iter: int = 100, tol: float = 1e-12):
    """:func:`levenberg_marquardt_range_q_numpy` or, under the numba backend, its compiled twin
    ``kernels.range_newton.levenberg_marquardt_range`` (same iteration and rules)."""
    if COMPILED:
        theta, f, it, converged = _compiled_lm(
            np.ascontiguousarray(Q, dtype=float), np.array(theta, dtype=float).reshape(3),
            max_iter, tol, LM_INITIAL_DAMPING, NEWTON_STOP, STEP_FLOOR, MAX_BACKTRACK)
        return theta, float(f), int(it), bool(converged)
    return levenberg_marquardt_range_q_numpy(Q, theta, max_iter, tol)


def levenberg_marquardt_range_q_numpy(Q: np.ndarray, theta, max_iter: int = 100,
                                      tol: float = 1e-12):
    """Newton / Levenberg-Marquardt for ``min x(theta)^T Q x(theta)``, x = [1, theta, |theta|^2]
    (the z-lifted eq 26). Returns ``(theta, cost, iterations, converged)``.

    Exact Hessian (half): ``L^T Q L + 2 (Q x)_z I`` (the only curvature of the lifting is
    d^2 |theta|^2 = 2 I). Where it is positive definite the Newton step with backtracking is
    tried first; otherwise (or without decrease) the damped GN step of ``range_gn`` (same damping
    rule). A Newton step below ``NEWTON_STOP (1 + |theta|)`` is the last one (no line search).
    """
    theta = np.asarray(theta, dtype=float).reshape(3)
    x, F, r = _linearise_range(Q, theta)
    f = float(F[3, 3])
    lam, converged, it = LM_INITIAL_DAMPING, False, 0
    for it in range(1, max_iter + 1):
        H = F[:3, :3]
        minus_g = -F[:3, 3]
        Hn = H.copy()
        Hn[_DIAG3, _DIAG3] += 2.0 * float(r[4])
        delta, newton = lapack.spd_solve(Hn, minus_g)
        scale_th = 1.0 + math.sqrt(float(theta @ theta))
        improved = False
        if newton:
            size = math.sqrt(float(delta @ delta))
            if size < NEWTON_STOP * scale_th:
                theta = theta + delta
                f = f - float(minus_g @ delta)
                converged = True
                break
            step = 1.0
            for _ in range(MAX_BACKTRACK):
                th_new = theta + step * delta
                x_new, F_new, r_new = _linearise_range(Q, th_new)
                f_new = float(F_new[3, 3])
                if f_new <= f:
                    improved, size = True, step * size
                    break
                step *= 0.5
        if not improved:
            scale = np.maximum(H.diagonal(), 1e-12 * max(float(H.trace()), 1e-300))
            for _ in range(30):
                try:
                    st = lapack.solve(H + lam * np.diag(scale), minus_g)
                except np.linalg.LinAlgError:
                    lam *= 10.0
                    continue
                th_new = theta + st
                x_new, F_new, r_new = _linearise_range(Q, th_new)
                f_new = float(F_new[3, 3])
                size = math.sqrt(float(st @ st))
                if f_new <= f or size < STEP_FLOOR * scale_th:
                    improved = True
                    break
                lam *= 10.0
            if improved:
                lam = max(lam / 10.0, 1e-12)
        if not improved:
            converged = True
            break
        rel = (f - f_new) / max(abs(f), 1e-300)
        theta, x, f, F, r = th_new, x_new, f_new, F_new, r_new
        if size < tol * scale_th or rel < tol:
            converged = True
            break
    return theta, f, it, converged
