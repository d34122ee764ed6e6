"""Numpy oracles of per-pose formulas whose one shipped implementation is a compiled kernel
(autotight_ros/kernels): test-only, written with numpy / LAPACK calls instead of scalar loops.

- the Q-only local solvers (``kernels.wahba_newton`` / ``kernels.range_newton`` behind
  ``local.q_solvers``): the tests check that the kernels take the same steps
  (test/test_kernels.py) and that the Q-only solvers reach the minimisers of the residual-based
  solvers (test/test_performance_paths.py);
- the Wahba cost matrix, the scalar-weighted closed form and the chart Jacobian of the Fisher
  information (``kernels.wahba_terms``).
"""

from __future__ import annotations

import math

import numpy as np

from autotight_ros.geometry.so3 import hat
from autotight_ros.linalg import lapack
from autotight_ros.local.q_solvers import (
    LM_INITIAL_DAMPING,
    MAX_BACKTRACK,
    MAX_ITER,
    NEWTON_STOP,
    STEP_FLOOR,
    TOL,
)

_ONE = np.ones(1)

# L(x) = (_WAHBA_L @ x).reshape(13, 6): rows 0..8 are -hat(c_j) (from vec(C) = x[:9]), rows 9..11
# the identity (from the homogenising entry x[12] = 1); column-major vec(C) as problems/wahba.py.
_WAHBA_L = np.zeros((13, 6, 13))
for _j in range(3):
    for _b in range(3):  # column b of -hat(c_j) is e_b x c_j, linear in c_j
        for _r in range(3):
            _WAHBA_L[3 * _j : 3 * _j + 3, _b, 3 * _j + _r] = np.cross(np.eye(3)[_b], np.eye(3)[_r])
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
    return np.array(
        [
            [1.0 - B * (a1 * a1 + a2 * a2), B * a0 * a1 - A * a2, B * a0 * a2 + A * a1],
            [B * a0 * a1 + A * a2, 1.0 - B * (a0 * a0 + a2 * a2), B * a1 * a2 - A * a0],
            [B * a0 * a2 - A * a1, B * a1 * a2 + A * a0, 1.0 - B * (a0 * a0 + a1 * a1)],
        ]
    )


def _wahba_x(C: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.concatenate((C.T.reshape(9), t, _ONE))


def _curvature(C: np.ndarray, r: np.ndarray) -> np.ndarray:
    """sym(M) - tr(M) I with M = C [r_1 r_2 r_3]^T: the phi-phi block that completes L^T Q L to
    the Hessian (half) of x^T Q x under the left perturbation."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = (C @ r[:9].reshape(3, 3)).tolist()
    tr = m00 + m11 + m22
    s01, s02, s12 = 0.5 * (m01 + m10), 0.5 * (m02 + m20), 0.5 * (m12 + m21)
    return np.array([[m00 - tr, s01, s02], [s01, m11 - tr, s12], [s02, s12, m22 - tr]])


def gauss_newton_wahba_q(
    Q: np.ndarray, C: np.ndarray, t: np.ndarray, max_iter: int = MAX_ITER, tol: float = TOL
):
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
        C, t, f, F, QLx = C_new, t_new, f_new, F_new, QLx_new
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


def _range_x(theta: np.ndarray) -> np.ndarray:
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
        theta, f, F, r = th_new, f_new, F_new, r_new
        if size < tol * scale_th or rel < tol:
            converged = True
            break
    return theta, f, it, converged


# ----------------------------------------------------------------------------- Wahba terms
_HATS = np.stack([hat(e) for e in np.eye(3)])  # E_i = e_i^, (3, 3, 3)
# (27, 9): maps row-major vec(C) to the rotation block [-vec(C E_0), -vec(C E_1), -vec(C E_2)]
_ROT_BLOCK = np.stack(
    [
        -np.matmul(B, _HATS).transpose(0, 2, 1).reshape(3, 9).T.reshape(27)
        for B in np.eye(9).reshape(9, 3, 3)
    ],
    axis=1,
)


def conditioned_chart_jacobian(cond, pose_orig) -> np.ndarray:
    """L = dx''/d[delta p_world, psi_world] (paper 001 eq 35 adapted to world-frame
    perturbations C = C_bar exp(-psi^), p = p_bar + delta p, and to the conditioned x'')."""
    C, inv_s = pose_orig.C, 1.0 / cond.scale
    v0, v1, v2 = (C.T @ pose_orig.t - cond.mbar).tolist()
    L = np.zeros((13, 6))
    # column i of the rotation block: -vec(C e_i^) (column-major vec), linear in vec(C)
    L[:9, 3:] = (_ROT_BLOCK @ C.reshape(9)).reshape(9, 3)
    L[9:12, :3] = C * inv_s
    L[9:12, 3:] = C @ np.array([[0.0, -v2, v1], [v2, 0.0, -v0], [-v1, v0, 0.0]]) * inv_s
    return L


def wahba_cost_matrix(landmarks, points, weights) -> np.ndarray:
    """Q = sum_k B_k^T W_k B_k for symmetric W_k with two (16|4 x N) @ (N x 9|3) products."""
    m = np.asarray(landmarks, dtype=float)
    p = np.asarray(points, dtype=float)
    W = np.asarray(weights, dtype=float)
    n = len(m)
    a = np.empty((n, 4))
    a[:, :3] = -m
    a[:, 3] = 1.0
    aa = (a[:, :, None] * a[:, None, :]).reshape(n, 16)
    Wp = np.matmul(W, p[:, :, None]).reshape(n, 3)
    Q = np.empty((13, 13))
    Q[:12, :12] = (aa.T @ W.reshape(n, 9)).reshape(4, 4, 3, 3).transpose(0, 2, 1, 3).reshape(12, 12)
    Q[:12, 12] = Q[12, :12] = (a.T @ Wp).reshape(12)
    Q[12, 12] = float(np.einsum("ki,ki->", p, Wp))
    return Q


def scalar_weights(weights: np.ndarray) -> np.ndarray:
    """w_k = 3 / trace(W_k^{-1}) by explicit inverses."""
    return 3.0 / np.trace(np.linalg.inv(np.asarray(weights, dtype=float)), axis1=1, axis2=2)


def procrustes(m: np.ndarray, p: np.ndarray, w: np.ndarray):
    """Weighted Procrustes (SVD, det fixed to +1): (C, t) with p ~ C m - t."""
    mbar, pbar = w @ m, w @ p
    M = (p - pbar).T @ (w[:, None] * (m - mbar))  # sum w p m^T
    U, S, Vt = np.linalg.svd(M)
    C = U @ Vt
    if np.linalg.det(C) < 0:  # reflection: flip the last singular direction (det = +1)
        U = U.copy()
        U[:, 2] = -U[:, 2]
        C = U @ Vt
    return C, C @ mbar - pbar


# ----------------------------------------------------------------------------- radius
DELTA_FACTOR = 256.0
EPS = float(np.finfo(float).eps)


def lifted_radius(
    w: np.ndarray,
    V: np.ndarray,
    x_hat: np.ndarray,
    cost: float,
    rho: float,
    h_index: int,
    x_norm_sq_bound: float | None,
    scale_h: float,
) -> float:
    """Bound on ``|x* - x_hat|`` for every feasible x* with ``f(x*) <= cost`` (lifted units).

    ``w, V``: eigen-decomposition of H (ascending); ``cost = x_hat^T Q x_hat``; ``rho`` such that
    ``x^T H x = f(x) + rho`` on the feasible set; ``scale_h`` bounds the round-off size of H
    (``|Q| + sum |y_k| |M_k|``); ``x_norm_sq_bound``: B >= |x*|^2 (None / inf: unknown).
    Returns inf when nothing can be proved (l_2 not positive, B needed but unknown, v_1[h] ~ 0).
    """
    if len(w) < 2 or not (np.all(np.isfinite(w)) and math.isfinite(cost) and math.isfinite(rho)):
        return float("inf")
    delta = DELTA_FACTOR * EPS * max(float(scale_h), 1.0)
    B = float("inf") if x_norm_sq_bound is None else float(x_norm_sq_bound)
    if not B > 0 or math.isnan(B):
        return float("inf")
    gap = float(cost) + float(rho)
    gap = max(gap, 0.0) + DELTA_FACTOR * EPS * (abs(float(cost)) + abs(float(rho)))
    l1, l2 = float(w[0]), float(w[1]) - delta
    if not l2 > 0:
        return float("inf")
    negative = max(0.0, -l1) + delta  # includes the round-off of H itself (times |x*|^2)
    if not math.isfinite(B):
        return float("inf")
    r = math.sqrt((gap + negative * B) / l2)
    v1 = V[:, 0]
    x = np.asarray(x_hat, dtype=float).reshape(-1)
    w_hat = x - float(v1 @ x) * v1  # part of x_hat orthogonal to v_1 (exact, known)
    vh = abs(float(v1[h_index]))
    if not vh > 1e-12:
        return float("inf")
    return float((r + math.sqrt(float(w_hat @ w_hat))) / vh)


# ----------------------------------------------------------------------------- rotation frame
# (``problems.wahba_frame.RotationFrame``; compiled: ``kernels.certificate.frame_setup`` and
# ``to_original``); ``self`` is the frame
def frame_search(self, Qn: np.ndarray, x: np.ndarray):
    """(S0, canonical min-norm multipliers y0', R) for the candidate x, or None when x is not
    of the layout (h != 1) or Q_uu is not positive definite. With :attr:`N0` and
    :attr:`Sk_rows` S0 defines the family search at x0 (``FamilySearch.from_compressed``).

    The free coordinates are eliminated first: with ``Q_s = Q - Q_:u Q_uu^-1 Q_u:`` (its u
    rows and columns vanish) ``H >= 0`` iff ``Q_uu > 0`` and the constrained block of
    ``H_s = Q_s + sum y_k M_k`` is PSD, because the constraints do not touch u (Schur
    complement). The search then runs on the 9x9 ``S(z) = (R U_r)^T H_s (R U_r)``, U_r the
    complement of x0 within (vec C, h), R = blkdiag(C, C, C, I, 1); the shear of T drops out
    of the Schur complement."""
    n = self.n
    if abs(float(x[-1]) - 1.0) > 1e-9:
        return None
    Qs = Qn
    if n > 10:
        X, ok = lapack.spd_solve(Qn[9 : n - 1, 9 : n - 1], Qn[9 : n - 1, :])
        if not ok:
            return None
        Qs = Qn - Qn[:, 9 : n - 1] @ X
    D = x[:9].reshape(3, 3).T  # columns c_1, c_2, c_3
    R = self.R_base.copy()
    R[0:3, 0:3] = D
    R[3:6, 3:6] = D
    R[6:9, 6:9] = D
    W = R @ self.Ur
    y0 = self.P0 @ -(R.T @ (Qs @ x))  # b' = -R^T Q_s x = -Q_s' x0
    S0 = W.T @ Qs @ W + (y0 @ self._Mc).reshape(9, 9)
    return S0, y0, R


def frame_to_original(self, yc: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Multipliers at x of canonical ones: ``sum y_k M_k = R (sum yc_k M_k) R^T`` (the shear
    of T does not act on the constraints, which do not touch u)."""
    n = self.n
    Ml = (yc @ self._mats_flat).reshape(n, n)
    return self._span_pinv @ (R @ Ml @ R.T).reshape(n * n)


# -- range consensus fits (kernels.range_consensus.fit_masks behind range_robust.fit_subsets) -----
def fit_subsets(anchors, ranges, sigmas, masks, start=None, iterations: int = 8):
    """Numpy transcription of ``estimators.range_robust.fit_subsets`` (batched over masks)."""
    A, r, s = (np.ascontiguousarray(v, dtype=float) for v in (anchors, ranges, sigmas))
    m = np.asarray(masks, dtype=float)
    w = m / (s * s)[None, :]
    starts = [_consensus_trilaterate(A, r, s, m)]
    if start is not None:
        starts.append(np.broadcast_to(np.asarray(start, float).reshape(1, 3), starts[0].shape))
    best_x, best_c = None, None
    for x0 in starts:
        x = _consensus_lm(A, r, w, x0.copy(), iterations)
        c = np.sum(w * (r[None, :] - np.linalg.norm(x[:, None, :] - A[None], axis=2)) ** 2, axis=1)
        if best_x is None:
            best_x, best_c = x, c
        else:
            better = c < best_c
            best_x[better], best_c[better] = x[better], c[better]
    res = (r[None, :] - np.linalg.norm(best_x[:, None, :] - A[None], axis=2)) / s[None, :]
    return best_x, best_c, res


def _consensus_trilaterate(A, r, s, m) -> np.ndarray:
    """Per mask: argmin over [x, z] of sum_k w_k (r_k^2 - |a_k|^2 + 2 a_k^T x - z)^2, the
    linearisation of paper 000 eq (26) with z = |x|^2 free; a small ridge for coplanar anchors."""
    rows = np.concatenate([2.0 * A, -np.ones((len(A), 1))], axis=1)  # (N, 4)
    rhs = np.sum(A * A, axis=1) - r * r  # rows . y = rhs
    wl = m / (4.0 * s * s * (r * r + s * s))[None, :]
    H = np.einsum("mk,ki,kj->mij", wl, rows, rows)
    g = np.einsum("mk,ki,k->mi", wl, rows, rhs)
    ridge = 1e-9 * np.trace(H, axis1=1, axis2=2)[:, None, None] + 1e-12
    y = np.linalg.solve(H + ridge * np.eye(4)[None], g[..., None])[..., 0]
    return y[:, :3]


def _consensus_lm(A, r, w, x, iterations: int) -> np.ndarray:
    lam = np.full(len(x), 1e-3)
    eye = np.eye(3)[None]

    def cost(p):
        return np.sum(w * (r[None, :] - np.linalg.norm(p[:, None, :] - A[None], axis=2)) ** 2, 1)

    c = cost(x)
    for _ in range(iterations):
        d = x[:, None, :] - A[None]
        dist = np.maximum(np.linalg.norm(d, axis=2), 1e-12)
        e = r[None, :] - dist
        J = -d / dist[..., None]  # de/dx
        H = np.einsum("mk,mki,mkj->mij", w, J, J)
        g = np.einsum("mk,mki,mk->mi", w, J, e)
        diag = np.einsum("mii->mi", H)[:, :, None] * eye
        step = np.linalg.solve(H + lam[:, None, None] * (diag + 1e-12 * eye), -g[..., None])[..., 0]
        xn = x + step
        cn = cost(xn)
        ok = cn <= c
        x[ok], c[ok] = xn[ok], cn[ok]
        lam = np.where(ok, lam * 0.3, lam * 10.0)
    return x


# --- pixel-space Gauss-Newton of a stereo pose (kernels.pixel_refine), vectorised numpy -------


def pixel_project_with_jacobian(camera, landmarks: np.ndarray, C: np.ndarray, p: np.ndarray):
    """(pixels (N,4), d pixels / d [delta p, psi] (N,4,6), depth z (N,)) of eq 38 at the camera
    point ``C (m - p)`` with ``C = C_bar exp(-psi^)``."""
    m = np.asarray(landmarks, dtype=float).reshape(-1, 3)
    rel = m - p
    pc = rel @ C.T
    x, y, z = pc[:, 0], pc[:, 1], pc[:, 2]
    fu, fv, b = camera.fu, camera.fv, camera.baseline
    with np.errstate(divide="ignore", invalid="ignore"):
        iz = 1.0 / z
        px = np.stack(
            [
                fu * x * iz + camera.cu,
                fv * y * iz + camera.cv,
                fu * (x - b) * iz + camera.cu,
                fv * y * iz + camera.cv,
            ],
            axis=1,
        )
        dproj = np.zeros((len(m), 4, 3))
        dproj[:, 0, 0] = fu * iz
        dproj[:, 0, 2] = -fu * x * iz * iz
        dproj[:, 1, 1] = fv * iz
        dproj[:, 1, 2] = -fv * y * iz * iz
        dproj[:, 2, 0] = fu * iz
        dproj[:, 2, 2] = -fu * (x - b) * iz * iz
        dproj[:, 3] = dproj[:, 1]
    dpc = np.zeros((len(m), 3, 6))
    dpc[:, :, :3] = -C
    dpc[:, :, 3:] = np.einsum("ij,kjl->kil", C, np.array([hat(v) for v in rel]))
    return px, dproj @ dpc, z


def pixel_refine(
    camera, info_p, landmarks, pixels, C0, p0, max_iterations=20, step_tol=1e-10, cost_rtol=1e-10
):
    """Same iteration as ``kernels.pixel_refine.refine`` with numpy / LAPACK:
    ``(C, p, cost, cost at start, info at start, info at fit, status, iterations)``."""
    m = np.asarray(landmarks, dtype=float).reshape(-1, 3)
    px = np.asarray(pixels, dtype=float).reshape(-1, 4)
    nan6 = np.full((6, 6), np.nan)

    def evaluate(C, p):
        pred, J, z = pixel_project_with_jacobian(camera, m, C, p)
        if not np.all(z > 0):
            return None
        r = px - pred
        Jw = np.einsum("ac,kcj->kaj", info_p, J)
        A = np.einsum("kai,kaj->ij", J, Jw)
        g = np.einsum("kai,ka->i", Jw, r)
        return float(np.sum((r @ info_p) * r)), A, g

    ev = evaluate(C0, p0)
    if ev is None:
        return C0, p0, math.inf, math.inf, nan6, nan6, 1, 0
    if not np.all(np.isfinite(px)):
        return C0, p0, math.inf, math.inf, nan6, nan6, 2, 0
    f, A, g = ev
    f0, info0 = f, A.copy()
    C, p, prev, it = C0.copy(), p0.copy(), math.inf, 0
    for it in range(1, max_iterations + 1):
        try:
            np.linalg.cholesky(A)
        except np.linalg.LinAlgError:
            break
        step = np.linalg.solve(A, g)
        rot, tra = np.linalg.norm(step[3:]), np.linalg.norm(step[:3])
        if not (np.isfinite(rot) and np.isfinite(tra)):
            break
        if rot > math.pi / 2:
            step = step * (math.pi / 2 / rot)
        alpha, moved = 1.0, False
        while alpha > 1e-4:
            Cc = C @ exp_so3_small(-alpha * step[3:])
            pc = p + alpha * step[:3]
            evc = evaluate(Cc, pc)
            if evc is not None and evc[0] <= f:
                C, p, (f, A, g), moved = Cc, pc, evc, True
                break
            alpha *= 0.5
        if (
            not moved
            or np.max(np.abs(alpha * step)) < step_tol
            or prev - f <= cost_rtol * max(f, 1.0)
        ):
            break
        prev = f
    return C, p, f, f0, info0, A, 0, it
