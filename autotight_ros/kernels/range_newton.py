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
    """x (d + 2), F = [L x]^T Q [L x] ((d + 1) x (d + 1)) and Q x, L = dx/dtheta =
    [0; I; 2 theta^T], d = len(theta); written as loops (a BLAS call per 5x5 product costs more
    than the arithmetic)."""
    d = theta.shape[0]
    n = d + 2
    LX = np.zeros((n, d + 1))
    LX[0, d] = 1.0
    z = 0.0
    for i in range(d):
        LX[1 + i, i] = 1.0
        LX[n - 1, i] = 2.0 * theta[i]
        LX[1 + i, d] = theta[i]
        z += theta[i] * theta[i]
    LX[n - 1, d] = z
    QLX = np.zeros((n, d + 1))
    for r in range(n):
        for c in range(d + 1):
            s = 0.0
            for k in range(n):
                s += Q[r, k] * LX[k, c]
            QLX[r, c] = s
    F = np.zeros((d + 1, d + 1))
    for a in range(d + 1):
        for c in range(d + 1):
            s = 0.0
            for k in range(n):
                s += LX[k, a] * QLX[k, c]
            F[a, c] = s
    return LX[:, d].copy(), F, QLX[:, d].copy()


@njit
def lu_solve(A, b, tiny=0.0):
    """(x, ok) by Gaussian elimination with partial pivoting; ok False when a pivot's magnitude
    is not above ``tiny`` (0: LAPACK dgesv's singular case, an exactly zero pivot)."""
    n = A.shape[0]
    M = A.copy()
    x = b.copy()
    for j in range(n):
        p = j
        for i in range(j + 1, n):
            if abs(M[i, j]) > abs(M[p, j]):
                p = i
        if not abs(M[p, j]) > tiny:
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
    """Returns ``(theta, cost, iterations, converged)``; theta (d,) with Q (d + 2, d + 2): d = 3
    the position, d = 2 the horizontal position at a declared tag height (the same eq 26)."""
    d = theta.shape[0]
    theta = theta.copy()
    x, F, r = _linearise(Q, theta)
    f = F[d, d]
    lam, converged, it = lm_initial_damping, False, 0
    th_new, f_new, F_new, r_new, size = theta, f, F, r, 0.0
    for it in range(1, max_iter + 1):
        H = F[:d, :d].copy()
        minus_g = -F[:d, d]
        Hn = H.copy()
        for i in range(d):
            Hn[i, i] += 2.0 * r[d + 1]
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
                f_new = F_new[d, d]
                if f_new <= f:
                    improved, size = True, step * size
                    break
                step *= 0.5
        if not improved:
            tr = 0.0
            for i in range(d):
                tr += H[i, i]
            floor = 1e-12 * max(tr, 1e-300)
            for _ in range(30):
                A = H.copy()
                for i in range(d):
                    A[i, i] += lam * max(H[i, i], floor)
                st, ok = lu_solve(A, minus_g)
                if not ok:
                    lam *= 10.0
                    continue
                th_new = theta + st
                x_new, F_new, r_new = _linearise(Q, th_new)
                f_new = F_new[d, d]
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
