"""One compiled call for an SDP pose: conditioning, the interior-point solve, the result.

``sdp.fast.FastSdpSolver`` calls :func:`solve_and_assemble` once per pose instead of the
Python/numpy steps around ``kernels.sdp_ipm``: ``Q`` symmetrised and divided by its Frobenius
norm (``sdp.conditioning.q_scale_of``), the IPM on the block of the constrained coordinates
(``ipm_solve_eliminated``, the full ``ipm_solve`` when ``Q_ff`` is not positive definite), then
from the primal ``X`` (paper 000 eq 7) and dual ``y`` (eq 8): the certificate matrix
``H = Q + rho A0 + sum lam_i A_i`` in the caller's units, the multipliers ``(rho, lam)`` mapped
back through the constraint norms, the primal cost ``<Q, X>``, the singular-value ratio of ``X``
(paper 000 III-C) and the rank-one extraction from the homogenising column (paper 001 VII-A).
Arrays in, arrays out; the fallback to Clarabel and every verdict stay in Python.
"""

from __future__ import annotations

import math

import numpy as np

from autotight_ros.kernels.backend import njit
from autotight_ros.kernels.sdp_ipm import (
    NOT_REDUCIBLE,
    SOLVED,
    ipm_solve,
    ipm_solve_eliminated,
)

#: status of :func:`solve_and_assemble` when ``Q`` has a non-finite entry (nothing solved)
Q_NOT_FINITE = -1


@njit
def condition_cost(Q):
    """(sym(Q), ||sym(Q)||_F or 1 when zero, finite flag): ``sdp.conditioning.as_dense`` and
    ``q_scale_of`` in one pass."""
    n = Q.shape[0]
    Qs = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            Qs[i, j] = 0.5 * (Q[i, j] + Q[j, i])
    flat = Qs.reshape(n * n)
    ss = np.dot(flat, flat)  # BLAS ddot, the sum np.linalg.norm forms
    scale = math.sqrt(ss)
    if not math.isfinite(scale):
        return Qs, scale, False
    return Qs, (scale if scale > 0.0 else 1.0), True


@njit
def singular_value_ratio(X):
    """lambda_1 / lambda_2 of the symmetric part of X (inf when lambda_2 <= 0 < lambda_1, NaN when
    lambda_1 <= 0): ``sdp.result.svr``."""
    n = X.shape[0]
    ev = np.linalg.eigvalsh(0.5 * (X + X.T))
    top = ev[n - 1]
    second = ev[n - 2] if n > 1 else 0.0
    if second <= 0.0:
        return math.inf if top > 0.0 else math.nan
    return top / second


@njit
def assemble(Qs, q_scale, X, y, mats_flat, norms, h_index):
    """(H, cost, rho, lam_kept, svr, x, x_ok) of a conditioned solve (X, y = (rho, lam) of
    ``H = Qs / q_scale + sum_k y_k M_k``): H in the caller's units, ``cost = <Qs, X>``,
    ``y * q_scale / norms`` split into rho and the kept lam, ``x = X[:, h] / sqrt(X[h, h])``
    (``x_ok`` False when ``X[h, h]`` is not a positive finite number)."""
    n, m = Qs.shape[0], y.shape[0]
    Hy = np.dot(y, mats_flat)  # BLAS dgemv, the product ConstraintSet.certificate_matrix forms
    H = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            H[i, j] = (Qs[i, j] / q_scale + Hy[i * n + j]) * q_scale
    cost = 0.0
    for i in range(n):
        for j in range(n):
            cost += Qs[i, j] * X[i, j]
    scaled = np.empty(m)
    for k in range(m):
        scaled[k] = y[k] * q_scale / norms[k]
    d = X[h_index, h_index]
    x = np.zeros(n)
    x_ok = math.isfinite(d) and d > 0.0
    if x_ok:
        r = math.sqrt(d)
        for i in range(n):
            x[i] = X[i, h_index] / r
    return H, cost, scaled[0], scaled[1:].copy(), singular_value_ratio(X), x, x_ok


@njit
def solve_and_assemble(
    Q,
    eliminate,
    s,
    f,
    bptr,
    bri,
    bci,
    bvv,
    bLg,
    ptr,
    ri,
    ci,
    vv,
    Lg,
    b,
    mats_flat,
    norms,
    h_index,
    xi,
    eta,
    tol_gap_abs,
    tol_gap_rel,
    tol_feas,
    max_iter,
):
    """Conditioning, IPM (eliminated block ``s`` with triplets ``b*`` when ``eliminate``, else or
    when ``Q_ff`` is not positive definite the full triplets) and :func:`assemble` of the
    multipliers ``-y_std``. Returns (status, iterations, q_scale, Qs, X, H, cost, rho, lam_kept,
    svr, x, x_ok); status 0 (``SOLVED``) means every output is set, ``Q_NOT_FINITE`` that Q has
    a non-finite entry, any other IPM code that only ``Qs`` and ``q_scale`` are."""
    n, m = Q.shape[0], b.shape[0]
    Qs, q_scale, finite = condition_cost(Q)
    empty_h = np.zeros((n, n))
    empty_l = np.zeros(max(m - 1, 0))
    if not finite:
        return (
            Q_NOT_FINITE,
            0,
            q_scale,
            Qs,
            empty_h,
            empty_h,
            math.nan,
            math.nan,
            empty_l,
            math.nan,
            np.zeros(n),
            False,
        )
    Qn = Qs / q_scale
    code = NOT_REDUCIBLE
    it = 0
    X = empty_h
    y = np.zeros(m)
    if eliminate:
        X, y, code, it = ipm_solve_eliminated(
            Qn,
            s,
            f,
            bptr,
            bri,
            bci,
            bvv,
            b,
            bLg,
            xi,
            eta,
            tol_gap_abs,
            tol_gap_rel,
            tol_feas,
            max_iter,
        )
    if code == NOT_REDUCIBLE:
        X, y, _, code, it = ipm_solve(
            Qn, ptr, ri, ci, vv, b, Lg, xi, eta, tol_gap_abs, tol_gap_rel, tol_feas, max_iter
        )
    if code != SOLVED:
        return (
            code,
            it,
            q_scale,
            Qs,
            X,
            empty_h,
            math.nan,
            math.nan,
            empty_l,
            math.nan,
            np.zeros(n),
            False,
        )
    H, cost, rho, lam, ratio, x, x_ok = assemble(Qs, q_scale, X, -y, mats_flat, norms, h_index)
    return code, it, q_scale, Qs, X, H, cost, rho, lam, ratio, x, x_ok


def warm_up() -> None:
    """Compile (or load from the kernel cache) :func:`solve_and_assemble` on a fixed 3x3 problem
    with one free coordinate (the argument types, not the sizes, select the machine code)."""
    C = np.array([[2.0, 0.5, 0.1], [0.5, 1.0, 0.2], [0.1, 0.2, 1.0]])
    ptr = np.array([0, 1, 3], dtype=np.int64)  # A_0 = e_1 e_1^T, A_1 = sym(e_0 e_1^T)
    ri = np.array([1, 0, 1], dtype=np.int64)
    ci = np.array([1, 1, 0], dtype=np.int64)
    vv = np.array([1.0, math.sqrt(0.5), math.sqrt(0.5)])
    mats = np.zeros((2, 3, 3))
    mats[0, 1, 1] = 1.0
    mats[1, 0, 1] = mats[1, 1, 0] = math.sqrt(0.5)
    solve_and_assemble(
        C,
        True,
        np.array([0, 1], dtype=np.int64),
        np.array([2], dtype=np.int64),
        ptr,
        ri,
        ci,
        vv,
        np.eye(2),
        ptr,
        ri,
        ci,
        vv,
        np.eye(2),
        np.array([1.0, 0.0]),
        mats.reshape(2, 9),
        np.ones(2),
        1,
        1.0,
        0.5,
        1e-9,
        1e-9,
        1e-9,
        50,
    )
