"""Compiled numeric parts of the certificate (paper 000 eq 9) and of the rotation-frame family
search (``sdp.multiplier_search``): arrays in, arrays out.

The certificate rule itself is written once, here (:func:`lower_bound`, :func:`relative_gap`,
:func:`gap_verdict`, with the round-off allowance :func:`judge_trial` and :func:`h_scale`), so
that a compiled route can judge its own candidates by it; every route reaches it through
``sdp.judge`` or, inside a fused kernel, directly. Which candidate is tried and what is published stays in ``sdp.certificate``.
"""

from __future__ import annotations

import math

import numpy as np

from autotight_ros.kernels.backend import njit
from autotight_ros.kernels.small import cholesky_lower, cholesky_solve

#: lambda_min(H) >= -UNKNOWN_B_EIG_TOL max(1, |H|_F) counts as H >= 0 when no bound B >= |x*|^2
#: is known (round-off allowance of :func:`lower_bound`)
UNKNOWN_B_EIG_TOL = 1e-12


@njit
def lower_bound(min_eig, rho, B, h_norm):
    """Sound lower bound ``f* >= -rho - max(0, -lambda_min(H)) B`` on the QCQP optimum from
    multipliers (rho, lam) with certificate matrix H (paper 000 eq 9; ``B >= |x*|^2``). Without a
    finite B only H >= 0 to round-off (``UNKNOWN_B_EIG_TOL``, relative to ``h_norm = |H|_F``)
    gives a bound, else -inf."""
    negative = -min_eig if min_eig < 0.0 else 0.0  # NaN: no negative part, as max(0, -nan)
    if negative == 0.0:
        return -rho
    if not math.isfinite(B):
        if negative <= UNKNOWN_B_EIG_TOL * max(1.0, h_norm):
            return -rho
        return -np.inf
    return -rho - negative * B


@njit
def relative_gap(cost, lower, floor):
    """Relative duality gap ``(q_hat - d) / max(|q_hat|, floor)`` (paper 000 IV-C)."""
    denom = max(abs(cost), floor)
    if denom == 0.0:
        return 0.0 if cost == lower else np.inf
    return (cost - lower) / denom


@njit
def gap_verdict(cost_n, lower_n, eps, roundoff, rdg_max, eps_max, rdg_floor):
    """(rdg, inconsistent, certified) of one multiplier vector (conditioned units): certified
    iff ``rdg <= rdg_max``, ``|H x|_inf <= eps_max`` and the bound is not above the feasible
    cost beyond ``roundoff`` (then the constraints are wrong: ``inconsistent``)."""
    gap = relative_gap(cost_n, lower_n, rdg_floor)
    inconsistent = lower_n > cost_n + roundoff
    certified = gap <= rdg_max and eps <= eps_max and not inconsistent
    return gap, inconsistent, certified


@njit
def allowance(scale_h, B, lower_n, cost_up0, allow0, rnd_tol, gamma_back):
    """(cost_up_n, allowance_n) of one multiplier vector (docs/certificate-radius.md,
    "Round-off of building Q"): ``(cost_up0, allow0)`` is the forward error of building Q at
    x_hat (``CostRoundoff.terms``; ``(cost_n, 0)`` for an exact Q); with a finite B the
    allowance adds ``delta_H B`` (delta_H = ``rnd_tol`` (1 + sum |y_k|) = ``rnd_tol scale_h``,
    H and its eigenvalues as computed) and ``gamma_back |lower_n|`` (the scaling back)."""
    if not math.isfinite(B):
        return cost_up0, allow0
    delta_h = rnd_tol * scale_h
    return cost_up0, allow0 + delta_h * B + gamma_back * abs(lower_n)


@njit
def roundoff_verdict(lower_n, gap, certified, cost_n, cost_up_n, allowance_n, rdg_max, floor):
    """(lower bound, rdg, certified) once the allowance enters: the bound drops by
    ``allowance_n`` and the gap is taken from ``cost_up_n >= f(x_hat)``, i.e. the rdg grows by
    ``(cost_up_n - cost_n + allowance_n) / max(|cost_n|, floor)`` (NaN: nothing proved)."""
    den = abs(cost_n)
    if floor > den:
        den = floor
    extra = (cost_up_n - cost_n) + allowance_n
    if not extra >= 0.0:  # NaN or inf - inf
        return -np.inf, np.inf, False
    gap2 = gap + extra / den
    return lower_n - allowance_n, gap2, certified and gap2 <= rdg_max


@njit
def judge_trial(
    cost_n,
    min_eig,
    rho,
    eps,
    roundoff,
    B,
    h_norm,
    scale_h,
    cost_up0,
    allow0,
    rnd_tol,
    gamma_back,
    rdg_max,
    eps_max,
    floor,
):
    """The judge's verdict on one multiplier vector (conditioned units, ``||Qn||_F = 1``), the
    rule written once: :func:`lower_bound` (B = inf when unknown; ``h_norm = |H|_F`` only read
    then), :func:`gap_verdict`, :func:`allowance`, :func:`roundoff_verdict`. Returns
    ``(lower_n, rdg, inconsistent, certified, cost_up_n, allowance_n)``."""
    lower = lower_bound(min_eig, rho, B, h_norm)
    gap, inconsistent, certified = gap_verdict(
        cost_n, lower, eps, roundoff, rdg_max, eps_max, floor
    )
    cost_up, allow = allowance(scale_h, B, lower, cost_up0, allow0, rnd_tol, gamma_back)
    lower2, gap2, certified2 = roundoff_verdict(
        lower, gap, certified, cost_n, cost_up, allow, rdg_max, floor
    )
    return lower2, gap2, inconsistent, certified2, cost_up, allow


@njit
def h_scale(y, margin):
    """Upper bound of ``scale_h = 1 + sum_k |y_k|`` (the round-off scale of H, paper 000 eq 9;
    docs/certificate-radius.md): the recursive sum ``s`` of the m + 1 non-negative terms has
    ``|s - exact| <= gamma_m exact`` (Higham, "Accuracy and Stability of Numerical Algorithms",
    eq 4.4 with Lemma 3.1, gamma_k = k u / (1 - k u)), so ``exact <= s / (1 - gamma_m)``; the
    caller's ``margin = 1 + 4 gamma_(m+1)`` covers that, the rounding of the margin and of the
    product ``s margin`` (:func:`h_margin`), for any summation order."""
    s = 1.0
    for k in range(y.shape[0]):
        s += abs(y[k])
    return s * margin


def h_margin(gamma_m1: float) -> float:
    """``margin`` of :func:`h_scale` for m multipliers from ``gamma_(m+1)``: ``1 + 4 gamma``
    with ``(1 + 4 gamma)(1 - u)^2 >= 1 + 2 gamma >= 1 / (1 - gamma_m)`` (gamma >= 2u)."""
    return 1.0 + 4.0 * gamma_m1


@njit
def certificate_matrix(Qn, y, mats_flat):
    """H = sym(Qn + sum_k y_k M_k) (conditioned units)."""
    n = Qn.shape[0]
    H = Qn + (y @ mats_flat).reshape(n, n)
    return 0.5 * (H + H.T)


@njit
def residual_and_eigenvalues(H, x):
    """(|H x|_inf, eigenvalues of the symmetric H ascending)."""
    return np.max(np.abs(H @ x)), np.linalg.eigvalsh(H)


@njit
def evaluate(Qn, x, y, mats_flat):
    """(H, |H x|_inf, eigenvalues of H) of one multiplier vector y."""
    H = certificate_matrix(Qn, y, mats_flat)
    eps, ev = residual_and_eigenvalues(H, x)
    return H, eps, ev


@njit
def frame_setup(Qn, x, Ur, P0, Mc):
    """Rotation-frame data of candidate x (``RotationFrame.search``): the free block
    u = x[9:n-1] eliminated by its Schur complement, R = blkdiag(C, C, C, I, 1), canonical
    min-norm multipliers y0c and S0 = (R Ur)^T H_s(y0c) (R Ur) with its eigen-decomposition.
    Returns (ok, S0, y0c, R, e, V); ok False when Q_uu is not positive definite."""
    n = Qn.shape[0]
    Qs = Qn.copy()
    if n > 10:
        nu = n - 10
        Lu, ok = cholesky_lower(Qn[9 : n - 1, 9 : n - 1].copy())  # one factor, n solves
        if not ok:
            return False, Qs, np.zeros(P0.shape[0]), Qs, np.zeros(9), np.zeros((9, 9))
        X = np.empty((nu, n))
        for j in range(n):
            X[:, j] = cholesky_solve(Lu, Qn[9 : n - 1, j].copy())
        Qs = Qn - np.ascontiguousarray(Qn[:, 9 : n - 1]) @ X
    R = np.eye(n)
    for b in range(3):
        for a in range(3):
            for j in range(3):
                R[3 * b + a, 3 * b + j] = x[3 * j + a]
    W = R @ Ur
    y0 = P0 @ -(R.T @ (Qs @ x))
    S0 = W.T @ Qs @ W + (y0 @ Mc).reshape(9, 9)
    e, V = np.linalg.eigh(0.5 * (S0 + S0.T))
    return True, S0, y0, R, e, V


@njit
def to_original(yc, R, mats_flat, span_pinv):
    """Multipliers at x of canonical ones: sum y_k M_k = R (sum yc_k M_k) R^T."""
    n = R.shape[0]
    Ml = (yc @ mats_flat).reshape(n, n)
    return span_pinv @ (R @ Ml @ R.T).reshape(n * n)


@njit
def family_start(S0, e):
    """Strictly feasible start of the barrier search: (t, kappa, e - t)."""
    t = e[0] - 1e-3 * max(1.0, np.max(np.abs(S0)))
    return t, S0.shape[0] / max(1e-12, abs(t)), e - t


@njit
def family_step(S0, rows, z, t, kappa, e, V, it, z_radius):
    """One damped Newton step of ``FamilySearch.candidates`` on compressed family directions
    ``rows`` (k*p, p). For ``it > 0`` the eigen-decomposition of S(z) - tI is computed here
    (``e``, ``V`` are ignored). Returns (go_on, z, t, kappa): go_on False where the numpy loop
    returns (S(z) - tI not positive definite, singular Newton system)."""
    k, p = z.shape[0], S0.shape[0]
    if it > 0:
        S = S0 + (z @ rows.reshape(k, p * p)).reshape(p, p)
        for i in range(p):
            S[i, i] -= t
        e, V = np.linalg.eigh(0.5 * (S + S.T))
    if e[0] <= 0:
        return False, z, t, kappa
    d2 = 1.0 / e
    B = V * np.sqrt(d2)
    G = np.zeros((k + 1, p * p))
    # G_i = B^T S_i B for all i in two products: A = [S_i B] stacked, then (S_i B)^T B
    A = np.ascontiguousarray(np.transpose((rows @ B).reshape(k, p, p), (0, 2, 1)))
    G[:k] = (A.reshape(k * p, p) @ B).reshape(k, p * p)
    for i in range(p):
        G[k, i * (p + 1)] = -d2[i]
    hess = G @ G.T
    grad = np.zeros(k + 1)
    for j in range(k + 1):
        s = 0.0
        for i in range(p):
            s += G[j, i * (p + 1)]
        grad[j] = -s
    grad[k] -= kappa
    if it == 0:
        for i in range(k):
            hess[i, i] += 2.0 / z_radius**2
    else:
        den = z_radius**2 - np.sum(z * z)
        for i in range(k):
            grad[i] += 2.0 * z[i] / den
            for j in range(k):
                hess[i, j] += 4.0 * z[i] * z[j] / den**2
            hess[i, i] += 2.0 / den
    try:
        step = -np.linalg.solve(hess, grad)
    except Exception:  # noqa: BLE001 - numba catches only Exception; singular Newton system: the numpy loop stops there too
        return False, z, t, kappa
    dec = -np.sum(grad * step)
    alpha = 1.0 if dec < 0.25 else 1.0 / (1.0 + math.sqrt(dec))
    z = z + alpha * step[:k]
    t = t + alpha * step[k]
    if dec < 1e-2:
        kappa *= 8.0
    return True, z, t, kappa


@njit
def preamble(Q, x, mats_rows, h_target):
    """Per-candidate data of ``Certifier.certify``: (q_scale, Qn, Qn x, x^T Qn x, MX, max
    |x^T M_k x - b_k|) with Q symmetrised, q_scale = ||Q||_F (1 for Q = 0; NaN when not finite),
    Qn = Q / q_scale and row k of MX = M_k x."""
    Qs = 0.5 * (Q + Q.T)
    q_scale = np.sqrt(np.sum(Qs * Qs))
    if q_scale == 0.0:
        q_scale = 1.0
    Qn = Qs / q_scale
    Qnx = Qn @ x
    n = x.shape[0]
    m = mats_rows.shape[0] // n
    MX = (mats_rows @ x).reshape(m, n)
    viol = MX @ x
    viol[0] -= h_target
    return q_scale, Qn, Qnx, np.sum(x * Qnx), MX, np.max(np.abs(viol))


@njit
def frame_first(Qn, x, Ur, P0, Mc, mats_flat, span_pinv, cert_mats_flat):
    """:func:`frame_setup`, then the canonical min-norm candidate mapped back and evaluated
    (H, |H x|_inf, eigenvalues; only meaningful when e[0] > 0, where the caller tries it)."""
    ok, S0, y0c, R, e, V = frame_setup(Qn, x, Ur, P0, Mc)
    n = Qn.shape[0]
    y = np.zeros(cert_mats_flat.shape[0])
    H = np.zeros((n, n))
    eps = np.nan
    ev = np.zeros(n)
    if ok and e[0] > 0:
        y = to_original(y0c, R, mats_flat, span_pinv)
        H, eps, ev = evaluate(Qn, x, y, cert_mats_flat)
    return ok, S0, y0c, R, e, V, y, H, eps, ev


@njit
def frame_next(
    S0,
    rows,
    z,
    t,
    kappa,
    e,
    V,
    it,
    z_radius,
    N0,
    y0c,
    R,
    Qn,
    x,
    mats_flat,
    span_pinv,
    cert_mats_flat,
):
    """:func:`family_step`, then its candidate mapped back and evaluated."""
    go, z, t, kappa = family_step(S0, rows, z, t, kappa, e, V, it, z_radius)
    n = Qn.shape[0]
    y = np.zeros(cert_mats_flat.shape[0])
    H = np.zeros((n, n))
    eps = np.nan
    ev = np.zeros(n)
    if go:
        y = to_original(y0c + N0 @ z, R, mats_flat, span_pinv)
        H, eps, ev = evaluate(Qn, x, y, cert_mats_flat)
    return go, z, t, kappa, y, H, eps, ev
