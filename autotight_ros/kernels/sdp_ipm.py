"""Compiled primal-dual interior-point method for the small dense SDP of paper 000 eq 7/8.

The one implementation of the IPM (test/ipm_oracle.py transcribes it in numpy for the tests;
docstring there: HKM direction, Mehrotra predictor-corrector, SDPT3's start and step rules, the
primal equation of each direction made exact with the constraints' Gram matrix), written as
scalar loops for n ~ 5..13 and m ~ 2..21 so one solve is one compiled call. The constraint
matrices enter as their non-zeros (both triangles): ``A_i = sum_k vv[k] e_ri[k] e_ci[k]^T`` for
``k`` in ``ptr[i]:ptr[i+1]``, and the Schur complement ``M_ij = <A_i, X A_j S^-1>`` is one
GEMM of the stacked sparse products ``X A_j`` and a gather at the non-zeros (``_schur_into``).
Arrays in, arrays out; the solve / fallback decision stays in ``sdp.ipm``.
"""

from __future__ import annotations

import math

import numpy as np

from autotight_ros.kernels.backend import njit
from autotight_ros.kernels.small import cholesky_into as _chol
from autotight_ros.kernels.small import cholesky_solve as _chol_solve

SOLVED, MAX_ITER, NUMERICAL, DIVERGED, STALLED, NOT_FINITE = 0, 1, 2, 3, 4, 5
DIVERGE_AT = 1e12
BISECTIONS = 6
BISECTIONS_PREDICTOR = 3
START_X, START_S = 1.0, 0.5


@njit
def _sym(Z):
    n = Z.shape[0]
    out = np.empty((n, n))
    for i in range(n):
        for j in range(i + 1):
            v = 0.5 * (Z[i, j] + Z[j, i])
            out[i, j] = v
            out[j, i] = v
    return out


@njit
def _pd_at(X, dX, t, W, L):
    n = X.shape[0]
    for i in range(n):
        for j in range(i + 1):
            W[i, j] = X[i, j] + t * dX[i, j]
    return _chol(W, L)


@njit
def _frob_dot(A, B):
    s = 0.0
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            s += A[i, j] * B[i, j]
    return s


@njit
def _all_finite(Z):
    for v in Z.ravel():
        if not math.isfinite(v):
            return False
    return True


@njit
def ipm_solve(C, ptr, ri, ci, vv, b, Lg, xi, eta, tol_gap_abs, tol_gap_rel, tol_feas, max_iter):
    """(X, y, S, status, iterations) of min <C,X> s.t. A(X) = b, X >= 0 and its dual
    max b^T y s.t. A*(y) + S = C, S >= 0; ``Lg`` the Cholesky factor of the constraints' Gram
    matrix, start ``X = xi I``, ``S = eta I`` (``START_X``, ``START_S``), ``y = 0``."""
    n, m = C.shape[0], b.shape[0]
    return ipm_solve_from(
        C,
        ptr,
        ri,
        ci,
        vv,
        b,
        Lg,
        xi * np.eye(n),
        np.zeros(m),
        eta * np.eye(n),
        tol_gap_abs,
        tol_gap_rel,
        tol_feas,
        max_iter,
    )


@njit
def _apply_into(ptr, ri, ci, vv, Z, out):
    """out_i = <A_i, Z>."""
    for i in range(ptr.shape[0] - 1):
        s = 0.0
        for k in range(ptr[i], ptr[i + 1]):
            s += vv[k] * Z[ri[k], ci[k]]
        out[i] = s


@njit
def _adjoint_into(ptr, ri, ci, vv, y, out):
    """out = A*(y) = sum_i y_i A_i."""
    out[:, :] = 0.0
    for i in range(ptr.shape[0] - 1):
        for k in range(ptr[i], ptr[i + 1]):
            out[ri[k], ci[k]] += y[i] * vv[k]


@njit
def _inverse_into(L, Li, out):
    """out = (L L^T)^-1 from the lower factor L (Li: scratch for L^-1)."""
    n = L.shape[0]
    for j in range(n):
        Li[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, n):
            s = 0.0
            for k in range(j, i):
                s -= L[i, k] * Li[k, j]
            Li[i, j] = s / L[i, i]
    for i in range(n):
        for j in range(i + 1):
            s = 0.0
            for k in range(i, n):
                s += Li[k, i] * Li[k, j]
            out[i, j] = s
            out[j, i] = s


@njit
def _schur_into(ptr, ri, ci, vv, X, Sinv, Z, P, M):
    """M_ij = <A_i, P_j>, P_j = (X A_j) S^-1: the m blocks X A_j (sparse columns
    v_b X[:, r_b] at column c_b) stacked into one (m n, n) matrix ``Z`` times S^-1 (one GEMM into
    ``P``), then gathered at the non-zeros of each A_i for i >= j (M is symmetric:
    <A_i, X A_j S^-1> = <A_j, X A_i S^-1> for symmetric A, X, S), the upper triangle copied."""
    m, n = ptr.shape[0] - 1, X.shape[0]
    Z[:, :] = 0.0
    for j in range(m):
        for bb in range(ptr[j], ptr[j + 1]):
            rb, cb, vb = ri[bb], ci[bb], vv[bb]
            for p in range(n):
                Z[j * n + p, cb] += vb * X[p, rb]
    np.dot(Z, Sinv, P)
    for j in range(m):
        base = j * n
        for i in range(j, m):
            s = 0.0
            for a in range(ptr[i], ptr[i + 1]):
                s += vv[a] * P[base + ri[a], ci[a]]
            M[i, j] = s
    for j in range(m):
        for i in range(j + 1, m):
            M[j, i] = M[i, j]


@njit
def _regularised_chol_into(M, T, L):
    """Cholesky factor ``L`` of M, else of M + delta max(diag M) I for delta = 1e-14, 1e-12
    (``T``: scratch); ok flag."""
    m = M.shape[0]
    scale = 0.0
    for i in range(m):
        scale = max(scale, abs(M[i, i]))
    T[:, :] = M
    for delta in (0.0, 1e-14, 1e-12):
        for i in range(m):
            T[i, i] = M[i, i] + delta * scale
        if _chol(T, L):
            return True
    return False


@njit
def _step_into(X, dX, gamma, bisections, W, L):
    """min(1, gamma * a_max), a_max: largest a with X + a dX Cholesky-factorable (halving, then
    ``bisections`` bisections); 0 when even a tiny step fails (``W``, ``L``: scratch)."""
    if _pd_at(X, dX, 1.0 / gamma, W, L):
        return 1.0
    t = 1.0 / gamma
    while True:
        t *= 0.5
        if t < 1e-14:
            return 0.0
        if _pd_at(X, dX, t, W, L):
            break
    lo, hi = t, 2.0 * t
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        if _pd_at(X, dX, mid, W, L):
            lo = mid
        else:
            hi = mid
    return gamma * lo


@njit
def _max_abs(Z):
    out = 0.0
    for v in Z.ravel():
        out = max(out, abs(v))
    return out


@njit
def _sym_direction(D, F, c, corrector, X, T):
    """D = sym(c F - X - T), or sym(-X - T) for the predictor (``corrector`` False)."""
    n = X.shape[0]
    for i in range(n):
        for j in range(i + 1):
            if not corrector:
                u = -X[i, j] - T[i, j]
                v = -X[j, i] - T[j, i]
            else:
                u = c * F[i, j] - X[i, j] - T[i, j]
                v = c * F[j, i] - X[j, i] - T[j, i]
            w = 0.5 * (u + v)
            D[i, j] = w
            D[j, i] = w


@njit
def _dual_direction(ptr, ri, ci, vv, Lm, rhs, Rd, adj, dS):
    """dy = M^-1 rhs (M = Lm Lm^T, the Schur complement) and dS = Rd - A*(dy); returns dy."""
    dy = _chol_solve(Lm, rhs)
    _adjoint_into(ptr, ri, ci, vv, dy, adj)
    n = Rd.shape[0]
    for i in range(n):
        for j in range(n):
            dS[i, j] = Rd[i, j] - adj[i, j]
    return dy


@njit
def _sum_times(K, A, Sinv, T, out):
    """out = (K + A) S^-1 (``T``: scratch for K + A; may be ``A`` itself)."""
    n = K.shape[0]
    for i in range(n):
        for j in range(n):
            T[i, j] = K[i, j] + A[i, j]
    np.dot(T, Sinv, out)


@njit
def _make_primal_exact(ptr, ri, ci, vv, Lg, rp, dX, ra, rr, adj):
    """dX += A*(G^-1 (rp - A(dX))), G = L_g L_g^T: the primal equation A(dX) = rp exact."""
    n = dX.shape[0]
    _apply_into(ptr, ri, ci, vv, dX, ra)
    for i in range(rp.shape[0]):
        rr[i] = rp[i] - ra[i]
    u = _chol_solve(Lg, rr)
    _adjoint_into(ptr, ri, ci, vv, u, adj)
    for i in range(n):
        for j in range(n):
            dX[i, j] += adj[i, j]


@njit
def ipm_solve_from(
    C, ptr, ri, ci, vv, b, Lg, X0, y0, S0, tol_gap_abs, tol_gap_rel, tol_feas, max_iter
):
    """:func:`ipm_solve` from the start ``(X0, y0, S0)`` (``X0``, ``S0`` positive definite; the
    method is infeasible-start, so neither needs to satisfy the constraints): the cold start of
    :func:`ipm_solve`, or a warm start (tools/sdp_warm_start.py measures what one saves).
    Every iterate, direction and scratch matrix lives in buffers allocated once per call (only
    the four triangular solves of an iteration return new m-vectors)."""
    n, m = C.shape[0], b.shape[0]
    X = X0.copy()
    S = S0.copy()
    y = y0.copy()
    nb = 1.0 + math.sqrt(np.sum(b * b))
    nc = 1.0 + math.sqrt(np.sum(C * C))
    Ls, Li, Sinv = np.zeros((n, n)), np.empty((n, n)), np.empty((n, n))
    Rd, adj, XRd = np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
    T1, T2, K = np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
    dX, dS = np.empty((n, n)), np.empty((n, n))
    W, Lw = np.zeros((n, n)), np.zeros((n, n))
    Z, P = np.empty((m * n, n)), np.empty((m * n, n))
    M, T, Lm = np.empty((m, m)), np.empty((m, m)), np.zeros((m, m))
    rp, ra, ra2, rr, rhs = np.empty(m), np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    dy = np.empty(m)
    for it in range(max_iter + 1):
        if not (_all_finite(X) and _all_finite(S) and _all_finite(y)):
            return X, y, S, NOT_FINITE, it
        _apply_into(ptr, ri, ci, vv, X, ra)
        for i in range(m):
            rp[i] = b[i] - ra[i]
        _adjoint_into(ptr, ri, ci, vv, y, adj)
        for i in range(n):
            for j in range(n):
                Rd[i, j] = C[i, j] - adj[i, j] - S[i, j]
        pobj, dobj = _frob_dot(C, X), np.sum(b * y)
        gap = max(abs(pobj - dobj), _frob_dot(X, S))
        if (
            math.sqrt(np.sum(rp * rp)) / nb <= tol_feas
            and math.sqrt(_frob_dot(Rd, Rd)) / nc <= tol_feas
            and (gap <= tol_gap_abs or gap <= tol_gap_rel * min(abs(pobj), abs(dobj)))
        ):
            return X, y, S, SOLVED, it
        if it == max_iter:
            return X, y, S, MAX_ITER, it
        if _max_abs(X) > DIVERGE_AT or _max_abs(y) > DIVERGE_AT:
            return X, y, S, DIVERGED, it
        if not _chol(S, Ls):
            return X, y, S, NUMERICAL, it
        _inverse_into(Ls, Li, Sinv)
        _schur_into(ptr, ri, ci, vv, X, Sinv, Z, P, M)
        if not _regularised_chol_into(M, T, Lm):
            return X, y, S, NUMERICAL, it
        mu = _frob_dot(X, S) / n
        np.dot(X, Rd, XRd)
        # predictor (sigma = 0, K = 0)
        np.dot(XRd, Sinv, T1)
        _apply_into(ptr, ri, ci, vv, T1, ra)
        for i in range(m):
            rhs[i] = b[i] + ra[i]
        dy = _dual_direction(ptr, ri, ci, vv, Lm, rhs, Rd, adj, dS)
        np.dot(X, dS, T1)
        np.dot(T1, Sinv, T2)
        _sym_direction(dX, Sinv, 0.0, False, X, T2)
        _make_primal_exact(ptr, ri, ci, vv, Lg, rp, dX, ra, rr, adj)
        ap = _step_into(X, dX, 1.0, BISECTIONS_PREDICTOR, W, Lw)
        bp = _step_into(S, dS, 1.0, BISECTIONS_PREDICTOR, W, Lw)
        mu_aff = 0.0
        for i in range(n):
            for j in range(n):
                mu_aff += (X[i, j] + ap * dX[i, j]) * (S[i, j] + bp * dS[i, j])
        mu_aff /= n
        expon = max(1.0, 3.0 * min(ap, bp) ** 2) if mu > 1e-6 else 3.0
        sigma = min(1.0, max(0.0, mu_aff / mu) ** expon)
        smu = sigma * mu
        # corrector: K = dX_p dS_p
        np.dot(dX, dS, K)
        _sum_times(K, XRd, Sinv, T1, T2)
        _apply_into(ptr, ri, ci, vv, Sinv, ra)
        _apply_into(ptr, ri, ci, vv, T2, ra2)
        for i in range(m):
            rhs[i] = b[i] - smu * ra[i] + ra2[i]
        dy = _dual_direction(ptr, ri, ci, vv, Lm, rhs, Rd, adj, dS)
        np.dot(X, dS, T1)
        _sum_times(K, T1, Sinv, T1, T2)
        _sym_direction(dX, Sinv, smu, True, X, T2)
        _make_primal_exact(ptr, ri, ci, vv, Lg, rp, dX, ra, rr, adj)
        gamma = 0.9 + 0.09 * min(ap, bp)
        a = _step_into(X, dX, gamma, BISECTIONS, W, Lw)
        bb = _step_into(S, dS, gamma, BISECTIONS, W, Lw)
        if a < 1e-10 and bb < 1e-10:
            return X, y, S, STALLED, it
        for i in range(n):
            for j in range(i + 1):
                v = 0.5 * ((X[i, j] + a * dX[i, j]) + (X[j, i] + a * dX[j, i]))
                X[i, j] = v
                X[j, i] = v
                w = 0.5 * ((S[i, j] + bb * dS[i, j]) + (S[j, i] + bb * dS[j, i]))
                S[i, j] = w
                S[j, i] = w
        for i in range(m):
            y[i] = y[i] + bb * dy[i]
    return X, y, S, MAX_ITER, max_iter


NOT_REDUCIBLE = 6  # Q_ff not positive definite: solve the full problem instead


@njit
def ipm_solve_eliminated(
    Qn, s, f, ptr, ri, ci, vv, b, Lg, xi, eta0, tol_gap_abs, tol_gap_rel, tol_feas, max_iter
):
    """:func:`ipm_solve` on the block ``s`` of the lifted coordinates after eliminating the free
    coordinates ``f`` that no constraint touches (``sdp.ipm`` docstring): cost
    ``Q' = Q_ss - Q_sf Q_ff^-1 Q_fs``, primal ``X = T X_ss T^T``, ``T = [I; -Q_ff^-1 Q_fs]``.
    The triplets index the block ``s``. (X, y, status, iterations); status ``NOT_REDUCIBLE``
    when the Cholesky factorisation of ``Q_ff`` fails."""
    n, ns, nf = Qn.shape[0], s.shape[0], f.shape[0]
    Qff = np.empty((nf, nf))
    for i in range(nf):
        for j in range(nf):
            Qff[i, j] = 0.5 * (Qn[f[i], f[j]] + Qn[f[j], f[i]])
    Lf = np.zeros((nf, nf))
    if not _chol(Qff, Lf):
        return np.zeros((n, n)), np.zeros(b.shape[0]), NOT_REDUCIBLE, 0
    K = np.empty((nf, ns))  # -Q_ff^-1 Q_fs
    for j in range(ns):
        col = np.empty(nf)
        for i in range(nf):
            col[i] = Qn[f[i], s[j]]
        sol = _chol_solve(Lf, col)
        for i in range(nf):
            K[i, j] = -sol[i]
    Qr = np.empty((ns, ns))
    for i in range(ns):
        for j in range(ns):
            v = Qn[s[i], s[j]]
            for k in range(nf):
                v += Qn[s[i], f[k]] * K[k, j]
            Qr[i, j] = v
    Qr = _sym(Qr)
    Xs, y, _, code, it = ipm_solve(
        Qr, ptr, ri, ci, vv, b, Lg, xi, eta0, tol_gap_abs, tol_gap_rel, tol_feas, max_iter
    )
    KX = np.dot(K, Xs)
    KXK = np.dot(KX, K.T)
    X = np.empty((n, n))
    for i in range(ns):
        for j in range(ns):
            X[s[i], s[j]] = Xs[i, j]
        for j in range(nf):
            X[f[j], s[i]] = KX[j, i]
            X[s[i], f[j]] = KX[j, i]
    for i in range(nf):
        for j in range(nf):
            X[f[i], f[j]] = KXK[i, j]
    return X, y, code, it


def warm_up() -> None:
    """Compile (or load from the kernel cache) :func:`ipm_solve` and :func:`ipm_solve_eliminated`
    on a fixed 3x3 problem (one free coordinate), so that the first SDP of a process, e.g. the
    first ``sdp_fallback`` of a node, does not pay the compilation. The argument types, not the
    sizes, select the machine code, so one call covers every problem size."""
    C = np.array([[2.0, 0.5, 0.1], [0.5, 1.0, 0.2], [0.1, 0.2, 1.0]])
    C /= math.sqrt(np.sum(C * C))
    ptr = np.array([0, 1, 3], dtype=np.int64)  # A_0 = e_1 e_1^T, A_1 = sym(e_0 e_1^T)
    ri = np.array([1, 0, 1], dtype=np.int64)
    ci = np.array([1, 1, 0], dtype=np.int64)
    vv = np.array([1.0, math.sqrt(0.5), math.sqrt(0.5)])
    b = np.array([1.0, 0.0])
    Lg = np.eye(2)
    ipm_solve(C[:2, :2].copy(), ptr, ri, ci, vv, b, Lg, START_X, START_S, 1e-9, 1e-9, 1e-9, 50)
    ipm_solve_eliminated(
        C,
        np.array([0, 1], dtype=np.int64),
        np.array([2], dtype=np.int64),
        ptr,
        ri,
        ci,
        vv,
        b,
        Lg,
        START_X,
        START_S,
        1e-9,
        1e-9,
        1e-9,
        50,
    )
