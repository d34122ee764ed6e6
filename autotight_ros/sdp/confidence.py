"""Certified confidence radius: the certificate radius with the gap raised by ``delta``.

docs/certificate-radius.md, "Confidence radius": for any multipliers (rho, lam) with
``H = Q + rho A0 + sum lam_i A_i``, every feasible x with ``f(x) <= f(x_hat) + delta`` satisfies
``x^T H x = f(x) + rho <= g + delta`` (g = f(x_hat) + rho), so the proof of the certificate radius
(sdp/radius.py) holds verbatim with ``g + delta``: every such x lies within

    R_delta = (sqrt((g + delta + max(0, -l_1) B) / l_2) + |P x_hat|) / |v_1[h]|

of x_hat, with ``B >= |x|^2`` for every feasible x of cost ``<= f(x_hat) + delta``. With
``delta = chi2.ppf(level, n_parameters)`` (the likelihood-ratio region of a chi-square-valued cost)
R_delta bounds every state that explains the data about as well as the estimate.

The multipliers are taken from a :class:`~autotight_ros.sdp.certificate.Certifier` (public
``certify``); H is rebuilt here from them exactly as the certifier does, and the round-off
allowances of sdp/radius.py apply.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from autotight_ros.sdp import radius
from autotight_ros.sdp.conditioning import q_scale_of


def lifted_confidence_radius(
    certifier,
    Q: np.ndarray,
    x_hat: np.ndarray,
    delta: float,
    x_norm_sq_bound: Callable[[float], float],
) -> tuple[float, float]:
    """(R_0, R_delta) in lifted units for the candidate ``x_hat`` (a feasible lift, h = 1):
    R_0 the certificate radius of the multipliers found, R_delta the confidence radius.
    ``x_norm_sq_bound(c)`` must bound ``|x|^2`` for every feasible x with cost ``<= c``."""
    Q = np.asarray(Q, dtype=float)
    x = np.asarray(x_hat, dtype=float).reshape(-1)
    if not (math.isfinite(delta) and delta >= 0):
        return math.inf, math.inf
    cost = float(x @ Q @ x)
    cert = certifier.certify(
        Q, x, lambda: x_norm_sq_bound(cost + delta), use_sdp=False, x_is_lift=True
    )
    if cert.inconsistent or cert.lam is None or cert.H is None or not math.isfinite(cert.rho):
        return math.inf, math.inf
    cons = certifier.constraints
    q_scale = q_scale_of(Q)
    lam = np.asarray(cert.lam, dtype=float).reshape(-1)
    y = np.concatenate([[float(cert.rho)], lam[cons.kept]]) * cons.norms / q_scale
    Qn = Q / q_scale
    Hn = cons.certificate_matrix(Qn, y)
    Hn = 0.5 * (Hn + Hn.T)
    if not np.all(np.isfinite(Hn)):
        return math.inf, math.inf
    w, V = np.linalg.eigh(Hn)
    rho_n = float(y[0] / cons.norms[0])
    cost_n = float(x @ Qn @ x)
    scale_h = 1.0 + float(np.sum(np.abs(y)))
    B = float(x_norm_sq_bound(cost + delta))
    r0 = radius.lifted_radius(w, V, x, cost_n, rho_n, certifier.h_index, B, scale_h)
    rd = radius.lifted_radius(
        w, V, x, cost_n + delta / q_scale, rho_n, certifier.h_index, B, scale_h
    )
    return float(r0), float(rd)


def block_confidence_radii(
    certifier,
    Q: np.ndarray,
    x_hat: np.ndarray,
    delta: float,
    x_norm_sq_bound: Callable[[float], float],
    blocks: tuple,
    extra_trace: slice | None = None,
) -> tuple[float, ...]:
    """Bounds on ``|x[block] - x_hat[block]|`` for every feasible x with
    ``f(x) <= f(x_hat) + delta``, one per index block (docs/certificate-radius.md,
    "Confidence radius", block form).

    With ``d = x - x_hat`` (``d[h] = 0``) and ``b = (H x_hat)`` without its h entry, (1) gives
    ``d^T H_s d + 2 b^T d <= delta + sum_k |y_k| |viol_k(x_hat)|``: an ellipsoid when H_s (H
    without row/column h, reduced by the round-off of H) is positive definite, centred at
    ``-H_s^-1 b`` with radius^2 ``rhs + b^T H_s^-1 b``; the largest ``|E d|`` over it is
    ``|E H_s^-1 b| + radius sqrt(lambda_max(E H_s^-1 E^T))``. ``extra_trace``: the index range
    of a rotation matrix vec(C) in x (its trace constraint is scanned, :data:`MU_GRID`). All inf
    when nothing is proved."""
    inf = tuple(math.inf for _ in blocks)
    Q = np.asarray(Q, dtype=float)
    x = np.asarray(x_hat, dtype=float).reshape(-1)
    if not (math.isfinite(delta) and delta >= 0):
        return inf
    cost = float(x @ Q @ x)
    B = float(x_norm_sq_bound(cost + delta))
    cert = certifier.certify(Q, x, lambda: B, use_sdp=False, x_is_lift=True)
    if cert.inconsistent or cert.lam is None or not math.isfinite(cert.rho) or not math.isfinite(B):
        return inf
    cons = certifier.constraints
    q_scale = q_scale_of(Q)
    lam = np.asarray(cert.lam, dtype=float).reshape(-1)
    y = np.concatenate([[float(cert.rho)], lam[cons.kept]]) * cons.norms / q_scale
    Hn = cons.certificate_matrix(Q / q_scale, y)
    Hn = 0.5 * (Hn + Hn.T)
    if not np.all(np.isfinite(Hn)):
        return inf
    n, h = len(x), certifier.h_index
    # constraint values of x_hat: x^T M_k x - b_k (b = 1 / |A0| for A0, else 0)
    viol = (cons.mats.reshape(len(cons.mats) * n, n) @ x).reshape(len(cons.mats), n) @ x
    viol[0] -= 1.0 / cons.norms[0]
    scale_h = 1.0 + float(np.sum(np.abs(y)))
    round_h = radius.DELTA_FACTOR * radius.EPS * scale_h  # |H_computed - H_exact|_2
    keep = np.array([i for i in range(n) if i != h])
    Hs = Hn[np.ix_(keep, keep)] - round_h * np.eye(n - 1)
    bvec = (Hn @ x)[keep]
    d_max = math.sqrt(B) + math.sqrt(float(x @ x))  # |d| <= |x| + |x_hat|
    rhs = (
        delta / q_scale
        + float(np.abs(y) @ np.abs(viol))
        + 2.0 * round_h * math.sqrt(float(x @ x)) * d_max
        + radius.DELTA_FACTOR * radius.EPS * (abs(cost / q_scale) + abs(float(y[0])))
    )
    pos = {int(i): k for k, i in enumerate(keep)}
    idxs = [[pos[int(i)] for i in block] for block in blocks]
    out = [math.inf] * len(blocks)
    # any exact constraint may be added to H without changing (1) on the feasible set: the
    # trace constraint <A_F, x x^T> = |c|^2 - 3 h^2 = 0 (rotations), scanned over mu
    A_F = trace_constraint(n, h, extra_trace) if extra_trace else None
    for mu in MU_GRID if A_F is not None else (0.0,):
        Hm = Hs if A_F is None or mu == 0.0 else Hs + mu * A_F[np.ix_(keep, keep)]
        bm = bvec if A_F is None or mu == 0.0 else bvec + mu * (A_F @ x)[keep]
        w, V = np.linalg.eigh(Hm)
        if not w[0] > 0:
            continue
        Hinv = (V / w) @ V.T
        centre = Hinv @ bm
        rad2 = rhs + float(bm @ centre)
        if not rad2 >= 0:
            continue
        for j, idx in enumerate(idxs):
            sub = Hinv[np.ix_(idx, idx)]
            lam_max = float(np.linalg.eigvalsh(0.5 * (sub + sub.T))[-1]) * (1.0 + 1e-9)
            r = float(np.linalg.norm(centre[idx]) + math.sqrt(rad2 * max(lam_max, 0.0)))
            out[j] = min(out[j], r)
    return tuple(out)


#: multipliers of the trace constraint tried by :func:`block_confidence_radii` (conditioned
#: units, ||Q||_F = 1); each gives a valid bound, the smallest is kept
MU_GRID = (0.0, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1)


def trace_constraint(n: int, h: int, rotation: slice) -> np.ndarray:
    """A_F with <A_F, x x^T> = |vec(C)|^2 - 3 h^2 (0 on rotations; paper 001 eq 25's trace)."""
    A = np.zeros((n, n))
    idx = np.arange(n)[rotation]
    A[idx, idx] = 1.0
    A[h, h] = -float(len(idx)) / 3.0
    return A


def family_basis(mats: np.ndarray, x: np.ndarray, rel_tol: float = 1e-9) -> tuple:
    """(U, S, Vt, rank) of ``G = [M_k x]_k`` (n x K): the multipliers y with ``H x = 0`` are
    ``y_min + Vt[rank:]^T mu`` (paper 000 eq 8: redundant constraints make them non-unique)."""
    G = np.ascontiguousarray(mats @ x).T
    U, S, Vt = np.linalg.svd(G, full_matrices=True)
    rank = int(np.sum(S > rel_tol * (S[0] if len(S) else 0.0)))
    return U, S, Vt, rank


def min_norm_multipliers(Qn: np.ndarray, mats: np.ndarray, x: np.ndarray, basis) -> np.ndarray:
    """Least-squares multipliers of ``(Qn + sum_k y_k M_k) x = 0`` (the KKT condition)."""
    U, S, Vt, rank = basis
    return -(Vt[:rank].T @ ((U[:, :rank].T @ (Qn @ x)) / S[:rank]))


def refine_family(Hs: np.ndarray, Ns: np.ndarray, E: np.ndarray, iters: int) -> np.ndarray:
    """mu minimising ``tr(E (Hs + sum_j mu_j N_j)^-1 E^T)`` (convex on the positive definite
    cone) by damped Newton steps that keep the matrix positive definite; zeros when nothing is
    gained. Any mu gives a valid bound (each N_j vanishes on the feasible set), this one a tight
    one in the directions E."""
    F = len(Ns)
    mu = np.zeros(F)
    if F == 0 or iters <= 0:
        return mu

    def objective(m: np.ndarray):
        X = Hs + np.tensordot(m, Ns, 1)
        try:
            np.linalg.cholesky(X)
        except np.linalg.LinAlgError:
            return math.inf, X, None
        Y = np.linalg.solve(X, E.T)
        return float(np.sum(E.T * Y)), X, Y

    f, X, Y = objective(mu)
    if not math.isfinite(f):
        return mu
    for _ in range(iters):
        NY = np.einsum("fij,jk->fik", Ns, Y)
        g = -np.einsum("ik,fik->f", Y, NY)
        n, m = Y.shape
        XiNY = np.linalg.solve(X, NY.transpose(1, 0, 2).reshape(n, F * m))
        XiNY = XiNY.reshape(n, F, m).transpose(1, 0, 2)
        hess = 2.0 * np.einsum("fik,gik->fg", NY, XiNY)
        try:
            step = -np.linalg.solve(hess + 1e-12 * max(np.trace(hess), 1e-300) * np.eye(F), g)
        except np.linalg.LinAlgError:
            break
        a = 1.0
        while a > 1e-2:
            f2, X2, Y2 = objective(mu + a * step)
            if f2 < f:
                break
            a *= 0.5
        else:
            break
        while a >= 1.0 and a < MAX_STEP_GROWTH:
            # the objective decays like 1 / |mu| towards its floor (Newton gains a fixed fraction
            # per step there): longer steps while they still gain
            f3, X3, Y3 = objective(mu + 2.0 * a * step)
            if not f3 < f2:
                break
            a, f2, X2, Y2 = 2.0 * a, f3, X3, Y3
        gain = f - f2
        mu, f, X, Y = mu + a * step, f2, X2, Y2
        if Y is None or gain <= REFINE_RTOL * f:
            break
    return mu


#: longest step of :func:`refine_family`, in Newton steps
MAX_STEP_GROWTH = 64.0

#: :func:`refine_family` stops when a step gains less than this fraction of the objective
REFINE_RTOL = 0.01


#: Newton steps of :func:`refine_family` (with the longer steps, 4 reach the bound of 8 to ~5 %,
#: within ~15 % of its optimum on 12-landmark stereo frames, docs/certificate-radius.md)
FAMILY_STEPS = 4


def linear_confidence_bounds(
    constraints,
    Q: np.ndarray,
    x_hat: np.ndarray,
    h_index: int,
    delta: float,
    B: float,
    maps: tuple,
    objective: np.ndarray | None = None,
    steps: int = FAMILY_STEPS,
    fallback: Callable[[], np.ndarray | None] | None = None,
) -> tuple[float, ...]:
    """Bounds on ``|E_j (x - x_hat)|`` for every feasible x with ``f(x) <= f(x_hat) + delta``,
    one per linear map ``E_j`` (rows over the whole lifted vector; the h column is unused):
    Corollary 2 of docs/certificate-radius.md with multipliers chosen here, without a second
    certificate. ``constraints``: the conditioned set of a Certifier (``.mats`` with A0 first,
    ``.norms``); ``B >= |x|^2`` for every such x. The multipliers are the least-squares solution
    of ``H x_hat = 0`` moved within its redundancy family to minimise ``tr(E H_s^-1 E^T)`` for
    ``E = objective`` (default: all maps stacked); ``fallback()`` may supply conditioned
    multipliers where that H_s is not positive definite. All inf when nothing is proved."""
    inf = tuple(math.inf for _ in maps)
    Q = np.asarray(Q, dtype=float)
    x = np.asarray(x_hat, dtype=float).reshape(-1)
    if not (math.isfinite(delta) and delta >= 0 and math.isfinite(B)):
        return inf
    q_scale = q_scale_of(Q)
    Qn = 0.5 * (Q + Q.T) / q_scale
    mats = constraints.mats
    n, h = len(x), int(h_index)
    keep = np.array([i for i in range(n) if i != h])
    Es = [np.asarray(E, dtype=float)[:, keep] for E in maps]
    basis = family_basis(mats, x)
    y = min_norm_multipliers(Qn, mats, x, basis)
    null = basis[2][basis[3] :]
    Hn = Qn + np.tensordot(y, mats, 1)
    Hn = 0.5 * (Hn + Hn.T)
    Hs = Hn[np.ix_(keep, keep)]
    if not _positive_definite(Hs) and fallback is not None:
        y_fb = fallback()
        if y_fb is None:
            return inf
        y = np.asarray(y_fb, dtype=float)
        Hn = Qn + np.tensordot(y, mats, 1)
        Hn = 0.5 * (Hn + Hn.T)
        Hs = Hn[np.ix_(keep, keep)]
    if len(null) and steps > 0 and _positive_definite(Hs):
        Ns = np.tensordot(null, mats, 1)
        Ns = 0.5 * (Ns + np.swapaxes(Ns, 1, 2))[:, keep][:, :, keep]
        Eo = np.vstack(Es) if objective is None else np.asarray(objective, float)[:, keep]
        mu = refine_family(Hs, Ns, Eo, steps)
        if np.any(mu != 0.0):
            y = y + null.T @ mu
            Hn = Qn + np.tensordot(y, mats, 1)
            Hn = 0.5 * (Hn + Hn.T)
    return _ellipsoid_bounds(
        Hn, y, mats, constraints.norms, x, h, keep, delta / q_scale, q_scale, Q, B, Es
    )


def _positive_definite(X: np.ndarray) -> bool:
    try:
        np.linalg.cholesky(X)
    except np.linalg.LinAlgError:
        return False
    return True


def _ellipsoid_bounds(Hn, y, mats, norms, x, h, keep, delta_n, q_scale, Q, B, Es):
    """Corollary 2 with the round-off allowances of :func:`block_confidence_radii`."""
    inf = tuple(math.inf for _ in Es)
    if not np.all(np.isfinite(Hn)):
        return inf
    n = len(x)
    viol = (mats.reshape(len(mats) * n, n) @ x).reshape(len(mats), n) @ x
    viol[0] -= 1.0 / norms[0]
    scale_h = 1.0 + float(np.sum(np.abs(y)))
    round_h = radius.DELTA_FACTOR * radius.EPS * scale_h
    Hs = Hn[np.ix_(keep, keep)] - round_h * np.eye(len(keep))
    bvec = (Hn @ x)[keep]
    xn = math.sqrt(float(x @ x))
    cost = float(x @ Q @ x)
    rhs = (
        delta_n
        + float(np.abs(y) @ np.abs(viol))
        + 2.0 * round_h * xn * (math.sqrt(B) + xn)
        + radius.DELTA_FACTOR * radius.EPS * (abs(cost / q_scale) + abs(float(y[0])))
    )
    w, V = np.linalg.eigh(Hs)
    if not w[0] > 0:
        return inf
    Hinv = (V / w) @ V.T
    centre = Hinv @ bvec
    rad2 = rhs + float(bvec @ centre)
    if not rad2 >= 0:
        return inf
    out = []
    for E in Es:
        lam_max = float(np.linalg.eigvalsh(E @ Hinv @ E.T)[-1]) * (1.0 + 1e-9)
        out.append(float(np.linalg.norm(E @ centre) + math.sqrt(rad2 * max(lam_max, 0.0))))
    return tuple(out)
