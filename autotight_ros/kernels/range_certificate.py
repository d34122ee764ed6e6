"""One compiled call for the arithmetic of a certified range-only fix (z lifting, paper 000
eqs 26-27).

:func:`certified_fix` does, in order, what the general path of ``estimators.range_only``
computes for one fix: validation of the numbers, conditioning (``_condition``), weights (``range_weights``),
Q (``_RangeAdapter._cost_matrix``), the start from Q (``_initial_position``), the local solve
(``kernels.range_newton.levenberg_marquardt_range``), the certificate preamble, the min-norm
multipliers of the full-rank QR branch of ``LocalMultipliers.min_norm_multipliers`` (a
column-pivoted Householder QR written out here: LAPACK's ``dgeqp3`` has no numba binding), H, |H x|_inf and the
eigenvalues (``Judge.evaluate``), the round-off allowance, the bound B (``x_norm_sq_bound``), the
radius, the covariance information and the mirror twin's local solve (``ambiguity.range_mirror``).

It is the local step of ``SolverCore.run_local_certify`` for a z-lifted fix
(``estimators.range_only._RangeAdapter.local_step``). Kernels, not decisions: it returns numbers
and an ``ok`` flag that only says "the numbers exist" (finite data, the Q start applies); every
threshold and every certified / not decision is taken afterwards by the one judge
(``sdp.certificate.Certifier.certify``, the min-norm candidate as evaluated here) and the
estimator's checks (radius, mirror twin, covariance).
"""

from __future__ import annotations

import math

import numpy as np

from autotight_ros.kernels.backend import njit
from autotight_ros.kernels.certificate import certificate_matrix, preamble
from autotight_ros.kernels.radius import all_finite as _finite
from autotight_ros.kernels.radius import mirror_through_plane, radius_of_eigh, roundoff
from autotight_ros.kernels.range_newton import information_z, levenberg_marquardt_range
from autotight_ros.kernels.roundoff import range_sigma
from autotight_ros.kernels.small import spd_solve


@njit
def pivoted_qr_min_norm(MX, b):
    """(y, d, ok) for ``MX^T y = b`` with MX (m, n), m <= n: column-pivoted Householder QR
    ``MX P = Qh R`` (pivot = the remaining column of largest norm, the first on ties, as
    ``dgeqp3``), ``d = |diag R|`` (the caller's rank test) and the full-rank solution
    ``y = Qh w`` with ``(R R^T) w = R P^T b`` (Cholesky, as the numpy path); ok False (y zeros)
    when that Cholesky fails."""
    m, n = MX.shape
    A = MX.copy()
    perm = np.arange(n)
    k = min(m, n)
    V = np.zeros((k, m))
    beta = np.zeros(k)
    for j in range(k):
        best, p = -1.0, j
        for c in range(j, n):
            s = 0.0
            for i in range(j, m):
                s += A[i, c] * A[i, c]
            if s > best:
                best, p = s, c
        if p != j:
            for i in range(m):
                A[i, j], A[i, p] = A[i, p], A[i, j]
            perm[j], perm[p] = perm[p], perm[j]
        normx = 0.0
        for i in range(j, m):
            normx += A[i, j] * A[i, j]
        normx = math.sqrt(normx)
        if normx == 0.0:
            continue
        sign = 1.0 if A[j, j] >= 0.0 else -1.0
        vv = 0.0
        for i in range(j, m):
            V[j, i] = A[i, j]
        V[j, j] += sign * normx
        for i in range(j, m):
            vv += V[j, i] * V[j, i]
        beta[j] = 2.0 / vv
        for c in range(j, n):
            s = 0.0
            for i in range(j, m):
                s += V[j, i] * A[i, c]
            s *= beta[j]
            for i in range(j, m):
                A[i, c] -= s * V[j, i]
    d = np.zeros(k)
    for i in range(k):
        d[i] = abs(A[i, i])
    R = np.zeros((k, n))
    for i in range(k):
        for c in range(i, n):
            R[i, c] = A[i, c]
    Pb = np.empty(n)
    for c in range(n):
        Pb[c] = b[perm[c]]
    w, ok = spd_solve(R @ R.T, R @ Pb)
    y = np.zeros(m)
    if not ok:
        return y, d, False
    y[:k] = w
    for j in range(k - 1, -1, -1):
        s = 0.0
        for i in range(j, m):
            s += V[j, i] * y[i]
        s *= beta[j]
        for i in range(j, m):
            y[i] -= s * V[j, i]
    return y, d, True


#: det / trace^3 of a PSD 3x3 matrix is a lower bound on lambda_min / lambda_max; this many times
#: above the caller's cut-off, LAPACK's ratio is above the cut-off too and need not be computed
SCATTER_MARGIN = 100.0
#: the mirror normal from the 3x3 scatter instead of the SVD of the anchors only when the two
#: smallest squared singular values are this far apart relative to the largest (both methods
#: then give the same normal to ~1e-12; else the SVD, as the general path)
GRAM_GAP_MIN = 1e-3


@njit
def _scatter_well_conditioned(S, rcond):
    """``_RangeAdapter._initial_position``'s test lambda_min(S) > rcond lambda_max(S) on the
    anchor scatter S (PSD, 3x3): decided by det(S) / tr(S)^3 <= lambda_min / lambda_max when
    that bound is SCATTER_MARGIN times above rcond, else by LAPACK's eigenvalues as there."""
    tr = S[0, 0] + S[1, 1] + S[2, 2]
    det = (
        S[0, 0] * (S[1, 1] * S[2, 2] - S[1, 2] * S[2, 1])
        - S[0, 1] * (S[1, 0] * S[2, 2] - S[1, 2] * S[2, 0])
        + S[0, 2] * (S[1, 0] * S[2, 1] - S[1, 1] * S[2, 0])
    )
    if tr > 0.0 and det > SCATTER_MARGIN * rcond * tr * tr * tr:
        return True
    dd = np.linalg.eigvalsh(S.copy())
    return dd[0] > rcond * dd[2]


@njit
def _mirror_start(points, p):
    """``radius.mirror_through_plane`` (normal = last right singular vector of the centred
    points) with the normal taken from the eigen-decomposition of the 3x3 scatter when its two
    smallest eigenvalues are well separated (GRAM_GAP_MIN)."""
    m = points.shape[0]
    c = np.zeros(3)
    for i in range(m):
        c += points[i]
    c /= m
    S = np.zeros((3, 3))
    for i in range(m):
        for a in range(3):
            for b in range(3):
                S[a, b] += (points[i, a] - c[a]) * (points[i, b] - c[b])
    w, V = np.linalg.eigh(S)
    if not (w[2] > 0.0 and w[1] - w[0] > GRAM_GAP_MIN * w[2]):
        return mirror_through_plane(points, p)
    normal = V[:, 0]
    s = 0.0
    for j in range(3):
        s += (p[j] - c[j]) * normal[j]
    return p - 2.0 * s * normal


@njit
def _lift(theta):
    x = np.empty(5)
    x[0] = 1.0
    x[1:4] = theta
    x[4] = np.sum(theta * theta)
    return x


@njit
def certified_fix(
    anchors,
    ranges,
    sigmas,
    has_sigmas,
    init,
    has_init,
    mats_rows,
    mats_flat,
    h_target,
    norm0,
    h_index,
    init_rcond,
    lm_max_iter,
    lm_tol,
    lm_damping,
    newton_stop,
    step_floor,
    max_backtrack,
    tol,
):
    """Numbers of one certified fix (module docstring). ``anchors`` (N, 3), ``ranges`` (N,),
    ``sigmas`` (N,) when ``has_sigmas``, ``init`` (3,) when ``has_init``; the constraint data
    of the Certifier (``mats_rows``, ``mats_flat``, ``h_target``, ``norms[0]``, ``h_index``);
    the LM constants of ``local.q_solvers``; ``tol = sdp.radius.DELTA_FACTOR * EPS``.

    Returns ``(ok, abar, scale, theta, x, q_scale, cost_n, max_viol, d, y, Hn, eps, ev,
    round_off, B, radius, info_ev, cov_c, twin, twin_cost, q_norm, Q, Qn, Qnx, MX, sigma)``
    (``Qn, Qnx, MX``: the certificate preamble at x; ``sigma``: ``kernels.roundoff.range_sigma``
    of the data as conditioned here, the forward error of building Q); conditioned units throughout
    (``theta``, ``twin``; ``Hn`` and ``cost_n`` on Q / q_scale). ok False: data not finite,
    negative ranges, sigmas not > 0, or the Q start does not apply (coplanar anchors): the
    caller then validates the data (its error) or starts from the linear trilateration."""
    N = anchors.shape[0]
    m = mats_flat.shape[0]
    z3 = np.zeros(3)
    z5 = np.zeros((5, 5))
    bad = (
        False,
        z3,
        1.0,
        z3,
        np.zeros(5),
        np.nan,
        np.nan,
        np.nan,
        np.zeros(m),
        np.zeros(m),
        z5,
        np.nan,
        np.zeros(5),
        np.nan,
        np.nan,
        np.inf,
        z3,
        np.zeros((3, 3)),
        z3,
        np.nan,
        np.nan,
        z5,
        z5,
        np.zeros(5),
        np.zeros((m, 5)),
        np.nan,
    )
    if N < 1 or m > 5:
        return bad
    for k in range(N):
        if not (math.isfinite(ranges[k]) and ranges[k] >= 0.0):
            return bad
        for j in range(3):
            if not math.isfinite(anchors[k, j]):
                return bad
        if has_sigmas and not (math.isfinite(sigmas[k]) and sigmas[k] > 0.0):
            return bad
    # conditioning: centre on the anchors' mean, scale by their RMS spread
    abar = np.zeros(3)
    for k in range(N):
        abar += anchors[k]
    abar *= 1.0 / N
    ac = np.empty((N, 3))
    ss = 0.0
    for k in range(N):
        for j in range(3):
            ac[k, j] = anchors[k, j] - abar[j]
            ss += ac[k, j] * ac[k, j]
    s = math.sqrt(ss / N)
    if not math.isfinite(s) or s < 1e-9:
        s = 1.0
    ac /= s
    r = ranges / s
    r2 = r * r
    w = np.ones(N)
    if has_sigmas:
        for k in range(N):
            v = (sigmas[k] / s) ** 2
            w[k] = 1.0 / (4.0 * v * (r2[k] + v))
    # Q = R^T diag(w) R, rows [d_k^2 - |m_k|^2, 2 m_k, -1]
    an = np.empty(N)
    R = np.empty((N, 5))
    for k in range(N):
        a2 = ac[k, 0] ** 2 + ac[k, 1] ** 2 + ac[k, 2] ** 2
        an[k] = math.sqrt(a2)
        R[k, 0] = r2[k] - a2
        for j in range(3):
            R[k, 1 + j] = 2.0 * ac[k, j]
        R[k, 4] = -1.0
    WR = R.copy()
    for k in range(N):
        WR[k] *= w[k]
    Q = R.T @ WR
    Q = 0.5 * (Q + Q.T)
    if not _finite(Q):
        return bad
    # start
    if has_init:
        start = (init - abar) / s
    else:
        sol, ok = spd_solve(Q[1:, 1:].copy(), -Q[1:, 0].copy())
        if not (ok and math.isfinite(np.sum(sol))):
            return bad
        if not _scatter_well_conditioned(Q[1:4, 1:4], init_rcond):
            return bad
        start = sol[:3].copy()
    theta = levenberg_marquardt_range(
        Q, start, lm_max_iter, lm_tol, lm_damping, newton_stop, step_floor, max_backtrack
    )[0]
    x = _lift(theta)
    for i in range(5):
        if not math.isfinite(x[i]):
            return bad
    q_scale, Qn, Qnx, cost_n, MX, max_viol = preamble(Q, x, mats_rows, h_target)
    if not math.isfinite(q_scale):
        return bad
    y, d, solved = pivoted_qr_min_norm(MX, -Qnx)
    Hn = certificate_matrix(Qn, y, mats_flat)
    if not (solved and _finite(Hn)):
        return bad
    eps = np.max(np.abs(Hn @ x))
    # one dsyevd of H for the eigenvalues of the test and the radius (the general path calls
    # it twice, values only and with vectors: the same numbers to the last bits)
    ev, V = np.linalg.eigh(Hn)
    round_off = roundoff(mats_rows, x, h_target, y, cost_n, tol)
    # B >= |x*|^2 (_RangeAdapter.x_norm_sq_bound) for the cost of x on the conditioned Q
    f = np.sum(x * (Q @ x))
    rb = np.inf
    for k in range(N):
        rb = min(rb, an[k] + math.sqrt(r2[k] + math.sqrt(max(f, 0.0) / w[k])))
    B = 1.0 + rb * rb + rb**4
    scale_h = 1.0 + np.sum(np.abs(y))
    rad = radius_of_eigh(ev, V, x, cost_n, y[0] / norm0, h_index, B, scale_h, tol)
    info_ev, cov_c = information_z(Hn * q_scale, theta)
    twin = levenberg_marquardt_range(
        Q,
        _mirror_start(ac, theta),
        lm_max_iter,
        lm_tol,
        lm_damping,
        newton_stop,
        step_floor,
        max_backtrack,
    )[0]
    xt = _lift(twin)
    twin_cost = np.sum(xt * (Q @ xt))
    q_norm = math.sqrt(np.sum(Q * Q))
    return (
        True,
        abar,
        s,
        theta,
        x,
        q_scale,
        cost_n,
        max_viol,
        d,
        y,
        Hn,
        eps,
        ev,
        round_off,
        B,
        rad,
        info_ev,
        cov_c,
        twin,
        twin_cost,
        q_norm,
        Q,
        Qn,
        Qnx,
        MX,
        range_sigma(anchors, ranges, sigmas, has_sigmas, abar, s),
    )
