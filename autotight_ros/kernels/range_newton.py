"""The range-only local solver behind ``local.q_solvers.levenberg_marquardt_range_q``:
Newton / Levenberg-Marquardt for ``min x(theta)^T Q x(theta)``, x = [1, theta, |theta|^2]
(paper 000 eq 26 with the z lifting, eq 27)."""

from __future__ import annotations

import math

import numpy as np

from autotight_ros.kernels.backend import njit
from autotight_ros.kernels.small import spd_solve


@njit
def _linearise(Q, theta):
    """x (5), F = [L x]^T Q [L x] (4x4) and Q x, L = dx/dtheta = [0; I; 2 theta^T]; written as
    loops (a BLAS call per 5x5 product costs more than the arithmetic)."""
    LX = np.zeros((5, 4))
    LX[0, 3] = 1.0
    for i in range(3):
        LX[1 + i, i] = 1.0
        LX[4, i] = 2.0 * theta[i]
        LX[1 + i, 3] = theta[i]
    LX[4, 3] = theta[0] * theta[0] + theta[1] * theta[1] + theta[2] * theta[2]
    QLX = np.zeros((5, 4))
    for r in range(5):
        for c in range(4):
            s = 0.0
            for k in range(5):
                s += Q[r, k] * LX[k, c]
            QLX[r, c] = s
    F = np.zeros((4, 4))
    for a in range(4):
        for c in range(4):
            s = 0.0
            for k in range(5):
                s += LX[k, a] * QLX[k, c]
            F[a, c] = s
    return LX[:, 3].copy(), F, QLX[:, 3].copy()


@njit
def _lu_solve(A, b):
    """(x, ok) by Gaussian elimination with partial pivoting; ok False when a pivot is exactly
    0 (LAPACK dgesv's singular case)."""
    n = A.shape[0]
    M = A.copy()
    x = b.copy()
    for j in range(n):
        p = j
        for i in range(j + 1, n):
            if abs(M[i, j]) > abs(M[p, j]):
                p = i
        if M[p, j] == 0.0:
            return x, False
        if p != j:
            for c in range(n):
                M[j, c], M[p, c] = M[p, c], M[j, c]
            x[j], x[p] = x[p], x[j]
        for i in range(j + 1, n):
            f = M[i, j] / M[j, j]
            for c in range(j, n):
                M[i, c] -= f * M[j, c]
            x[i] -= f * x[j]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for c in range(i + 1, n):
            s -= M[i, c] * x[c]
        x[i] = s / M[i, i]
    return x, True


@njit
def levenberg_marquardt_range(
    Q, theta, max_iter, tol, lm_initial_damping, newton_stop, step_floor, max_backtrack
):
    """Returns ``(theta, cost, iterations, converged)``."""
    theta = theta.copy()
    x, F, r = _linearise(Q, theta)
    f = F[3, 3]
    lam, converged, it = lm_initial_damping, False, 0
    th_new, f_new, F_new, r_new, size = theta, f, F, r, 0.0
    for it in range(1, max_iter + 1):
        H = F[:3, :3].copy()
        minus_g = -F[:3, 3]
        Hn = H.copy()
        for i in range(3):
            Hn[i, i] += 2.0 * r[4]
        delta, newton = spd_solve(Hn, minus_g)
        scale_th = 1.0 + math.sqrt(np.sum(theta * theta))
        improved = False
        if newton:
            size = math.sqrt(np.sum(delta * delta))
            if size < newton_stop * scale_th:
                theta = theta + delta
                f = f - np.sum(minus_g * delta)
                converged = True
                break
            step = 1.0
            for _ in range(max_backtrack):
                th_new = theta + step * delta
                x_new, F_new, r_new = _linearise(Q, th_new)
                f_new = F_new[3, 3]
                if f_new <= f:
                    improved, size = True, step * size
                    break
                step *= 0.5
        if not improved:
            tr = H[0, 0] + H[1, 1] + H[2, 2]
            floor = 1e-12 * max(tr, 1e-300)
            for _ in range(30):
                A = H.copy()
                for i in range(3):
                    A[i, i] += lam * max(H[i, i], floor)
                st, ok = _lu_solve(A, minus_g)
                if not ok:
                    lam *= 10.0
                    continue
                th_new = theta + st
                x_new, F_new, r_new = _linearise(Q, th_new)
                f_new = F_new[3, 3]
                size = math.sqrt(np.sum(st * st))
                if f_new <= f or size < step_floor * scale_th:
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


@njit
def information_z(H, theta):
    """(eigenvalues of I, I^-1) for the Fisher information I = L^T H L of the z lifting,
    L = dx/dtheta = [0; I; 2 theta^T] (paper 001 Lemma 1; ``sdp.covariance.fim_covariance``
    applies its positive-definiteness test to the eigenvalues)."""
    L = np.zeros((5, 3))
    for i in range(3):
        L[1 + i, i] = 1.0
        L[4, i] = 2.0 * theta[i]
    Hs = 0.5 * (H + H.T)
    info = L.T @ Hs @ L
    info = 0.5 * (info + info.T)
    ev, V = np.linalg.eigh(info)  # one dsyevd: the PD test and V diag(1/ev) V^T (as fim_covariance)
    cov = np.zeros((3, 3))
    if ev[0] > 0:
        cov = (V / ev) @ V.T
    return ev, 0.5 * (cov + cov.T)


@njit
def _cost2(Q, p0, p1):
    """x^T Q x at x = [1, p0, p1, p0^2 + p1^2]."""
    x = np.array([1.0, p0, p1, p0 * p0 + p1 * p1])
    f = 0.0
    for i in range(4):
        for j in range(4):
            f += x[i] * Q[i, j] * x[j]
    return f


@njit
def newton_range_2d(Q, start, max_iter):
    """Damped Newton on f(p) = x(p)^T Q x(p), x = [1, p, |p|^2] (paper 000 eq 26 in d = 2,
    a declared tag height: ``estimators.range_height``): gradient 2 L^T Q x, Hessian
    2 L^T Q L + 4 (Q x)_3 I, L = dx/dp; backtracking, a Levenberg shift when the Hessian is not
    positive definite (2 x 2, in scalars). Returns p (2,)."""
    q = Q
    p0, p1 = start[0], start[1]
    f = _cost2(q, p0, p1)
    for _ in range(max_iter):
        x = np.array([1.0, p0, p1, p0 * p0 + p1 * p1])
        qx = q @ x
        # L columns: l0 = [0, 1, 0, 2 p0], l1 = [0, 0, 1, 2 p1]
        g0 = 2.0 * (qx[1] + 2.0 * p0 * qx[3])
        g1 = 2.0 * (qx[2] + 2.0 * p1 * qx[3])
        l0 = np.array([0.0, 1.0, 0.0, 2.0 * p0])
        l1 = np.array([0.0, 0.0, 1.0, 2.0 * p1])
        ql0, ql1 = q @ l0, q @ l1
        h00 = 2.0 * np.sum(l0 * ql0) + 4.0 * qx[3]
        h11 = 2.0 * np.sum(l1 * ql1) + 4.0 * qx[3]
        h01 = 2.0 * np.sum(l0 * ql1)
        lam, improved = 0.0, False
        n0, n1, fn = p0, p1, f
        scale = max(abs(h00) + abs(h11), 1e-300)
        for _ in range(30):
            a00, a11 = h00 + lam, h11 + lam
            det = a00 * a11 - h01 * h01
            if a00 > 0.0 and det > 1e-14 * scale * scale:
                s0 = -(a11 * g0 - h01 * g1) / det
                s1 = -(a00 * g1 - h01 * g0) / det
                t = 1.0
                for _ in range(20):
                    n0, n1 = p0 + t * s0, p1 + t * s1
                    fn = _cost2(q, n0, n1)
                    if fn <= f:
                        improved = True
                        break
                    t *= 0.5
                if improved:
                    break
            lam = max(10.0 * lam, 1e-9 * scale)
        if not improved:
            break
        size = math.hypot(n0 - p0, n1 - p1)
        rel = (f - fn) / max(abs(f), 1e-300)
        p0, p1, f = n0, n1, fn
        if size < 1e-12 * (1.0 + math.hypot(p0, p1)) or rel < 1e-15:
            break
    out = np.empty(2)
    out[0], out[1] = p0, p1
    return out


@njit
def gauss_newton_horizontal(a, r, s, z0, start, iterations):
    """Gauss-Newton of ``sum_k ((r_k - |a_k - (p, z0)|) / s_k)^2`` over the horizontal p from
    ``start`` (2,) (the range residuals with a declared tag height, ``estimators.range_height``):
    2 x 2 normal equations per step. Returns (position (3,), chi2)."""
    n = a.shape[0]
    p0, p1 = start[0], start[1]
    for _ in range(iterations):
        h00 = h01 = h11 = b0 = b1 = 0.0
        for k in range(n):
            dx, dy, dz = p0 - a[k, 0], p1 - a[k, 1], z0 - a[k, 2]
            d = max(math.sqrt(dx * dx + dy * dy + dz * dz), 1e-9)
            e = (r[k] - d) / s[k]
            j0, j1 = dx / d / s[k], dy / d / s[k]
            h00 += j0 * j0
            h01 += j0 * j1
            h11 += j1 * j1
            b0 += j0 * e
            b1 += j1 * e
        det = h00 * h11 - h01 * h01
        if not det > 1e-300:
            break
        st0 = (h11 * b0 - h01 * b1) / det
        st1 = (h00 * b1 - h01 * b0) / det
        p0 += st0
        p1 += st1
        if math.sqrt(st0 * st0 + st1 * st1) < 1e-10:
            break
    chi2 = 0.0
    for k in range(n):
        dx, dy, dz = p0 - a[k, 0], p1 - a[k, 1], z0 - a[k, 2]
        e = (r[k] - math.sqrt(dx * dx + dy * dy + dz * dz)) / s[k]
        chi2 += e * e
    out = np.empty(3)
    out[0], out[1], out[2] = p0, p1, z0
    return out, chi2
