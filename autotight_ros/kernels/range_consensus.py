"""Compiled subset fits of the range consensus front end (``estimators/range_robust.py``).

``fit_masks`` is the arithmetic of ``range_robust.fit_subsets`` as scalar loops: per anchor mask,
the linear trilateration start (paper 000 eq 26 linearised, z = |x|^2 free, ridge 1e-9 trace),
optionally a second start, Levenberg-Marquardt on ``sum_k m_k ((r_k - |x - a_k|) / s_k)^2``, the
better end point kept; then the normalised residuals of every anchor. No decisions.
"""

from __future__ import annotations

import math

import numpy as np

from autotight_ros.kernels.backend import njit
from autotight_ros.kernels.range_newton import lu_solve


@njit
def _solve_small(H, g, n):
    """x with H x = g (n <= 4, ``range_newton.lu_solve``); NaN when a pivot is <= 1e-300."""
    x, ok = lu_solve(H[:n, :n], g[:n], 1e-300)
    if not ok:
        x[:] = np.nan
    return x


@njit
def _cost(A, r, w, x):
    c = 0.0
    for k in range(A.shape[0]):
        if w[k] > 0.0:
            d = math.sqrt((x[0] - A[k, 0]) ** 2 + (x[1] - A[k, 1]) ** 2 + (x[2] - A[k, 2]) ** 2)
            c += w[k] * (r[k] - d) ** 2
    return c


@njit
def levenberg_marquardt(A, r, w, x0, iterations, dim=3):
    """Levenberg-Marquardt on sum_k w_k (r_k - |x - a_k|)^2 from x0 (w_k = 0: anchor left out)
    over the first ``dim`` coordinates of x (3: the position; 2: the horizontal position, z held
    at x0[2], a declared tag height); (x, cost)."""
    x = x0.copy()
    c = _cost(A, r, w, x)
    lam = 1e-3
    H = np.empty((dim, dim))
    g = np.empty(dim)
    jv = np.empty(3)
    for _ in range(iterations):
        H[:, :] = 0.0
        g[:] = 0.0
        for k in range(A.shape[0]):
            if w[k] <= 0.0:
                continue
            dx = x[0] - A[k, 0]
            dy = x[1] - A[k, 1]
            dz = x[2] - A[k, 2]
            d = max(math.sqrt(dx * dx + dy * dy + dz * dz), 1e-12)
            e = r[k] - d
            jv[0], jv[1], jv[2] = -dx / d, -dy / d, -dz / d
            for i in range(dim):
                for j in range(i, dim):
                    H[i, j] += w[k] * jv[i] * jv[j]
                g[i] += w[k] * jv[i] * e
        for i in range(dim):
            for j in range(i):
                H[i, j] = H[j, i]
        Hd = H.copy()
        for i in range(dim):
            Hd[i, i] += lam * (H[i, i] + 1e-12)
        step = _solve_small(Hd, -g.copy(), dim)
        ssum = 0.0
        for i in range(dim):
            ssum += step[i]
        if not math.isfinite(ssum):
            lam *= 10.0
            continue
        xn = x.copy()
        for i in range(dim):
            xn[i] = x[i] + step[i]
        cn = _cost(A, r, w, xn)
        if cn <= c:
            x, c = xn, cn
            lam *= 0.3
        else:
            lam *= 10.0
    return x, c


@njit
def fit_masks(A, r, s, masks, start, has_start, iterations):
    """(positions (M, 3), chi2 (M,), normalised residuals (M, N)) of every mask row."""
    M, N = masks.shape
    X = np.empty((M, 3))
    C = np.empty(M)
    R = np.empty((M, N))
    w = np.empty(N)
    H = np.empty((4, 4))
    g = np.empty(4)
    for m in range(M):
        for k in range(N):
            w[k] = 1.0 / (s[k] * s[k]) if masks[m, k] else 0.0
        H[:, :] = 0.0
        g[:] = 0.0
        for k in range(N):
            if not masks[m, k]:
                continue
            wl = 1.0 / (4.0 * s[k] * s[k] * (r[k] * r[k] + s[k] * s[k]))
            row = (2.0 * A[k, 0], 2.0 * A[k, 1], 2.0 * A[k, 2], -1.0)
            rhs = A[k, 0] ** 2 + A[k, 1] ** 2 + A[k, 2] ** 2 - r[k] * r[k]
            for i in range(4):
                g[i] += wl * row[i] * rhs
                for j in range(4):
                    H[i, j] += wl * row[i] * row[j]
        ridge = 1e-9 * (H[0, 0] + H[1, 1] + H[2, 2] + H[3, 3]) + 1e-12
        for i in range(4):
            H[i, i] += ridge
        y = _solve_small(H.copy(), g.copy(), 4)
        x0 = y[:3].copy()
        if not math.isfinite(x0[0] + x0[1] + x0[2]):
            x0[:] = 0.0
        xb, cb = levenberg_marquardt(A, r, w, x0, iterations)
        if has_start:
            x1, c1 = levenberg_marquardt(A, r, w, start, iterations)
            if c1 < cb:
                xb, cb = x1, c1
        X[m] = xb
        C[m] = cb
        for k in range(N):
            d = math.sqrt((xb[0] - A[k, 0]) ** 2 + (xb[1] - A[k, 1]) ** 2 + (xb[2] - A[k, 2]) ** 2)
            R[m, k] = (r[k] - d) / s[k]
    return X, C, R
