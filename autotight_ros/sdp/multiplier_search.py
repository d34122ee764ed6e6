"""Cheap search of the affine family of valid multipliers (no SDP solver call).

With redundant constraints the solutions of ``H(y) x_hat = 0`` form an affine family
``y = y0 + N z`` (N spans the null space of ``[M_0 x_hat, M_1 x_hat, ...]``). On the complement of
x_hat, ``S(z) = U^T H(y0 + N z) U`` (U orthonormal, ``U^T x_hat = 0``) must be PSD. We maximise
``t`` subject to ``S(z) - t I >= 0`` with damped Newton steps on the log-det barrier
``-kappa t - log det(S(z) - t I) - log(R^2 - |z|^2)``, started strictly feasible at
``z = 0, t < lambda_min(S(0))``, and stop as soon as ``t > 0``. This is a standard barrier method
for a tiny SDP (k + 1 variables, one (n-1)x(n-1) cone) written out because Clarabel's per-call
overhead (~1 ms) dominates at this size. The result is only a *candidate*: soundness comes from
re-evaluating the lower bound with the returned multipliers (certificate.py).
"""
from __future__ import annotations

from typing import Optional

import numpy as np

MAX_NEWTON = 40          # Newton steps (on Wahba with eq 25 the first step usually suffices)
Z_RADIUS = 1e3           # |z| <= R keeps the barrier problem bounded
NULL_RTOL = 1e-10        # singular values below this (relative) span the null space


def search_multipliers(Qn: np.ndarray, x: np.ndarray, MX: np.ndarray, mats: np.ndarray,
                       y0: np.ndarray, max_newton: int = MAX_NEWTON) -> Optional[np.ndarray]:
    """Multipliers y (same parametrisation as y0) with U^T H U > 0, or None if none was found."""
    n = len(x)
    _, s, Vt = np.linalg.svd(MX.T, full_matrices=True)
    rank = int(np.sum(s > NULL_RTOL * s[0])) if len(s) and s[0] > 0 else 0
    N = Vt[rank:].T
    k = N.shape[1]
    if k == 0:
        return None
    q, _ = np.linalg.qr(np.column_stack([x, np.eye(n)]))
    U = q[:, 1:n]
    S0 = U.T @ (Qn + np.tensordot(y0, mats, axes=1)) @ U
    Sk = U.T @ np.tensordot(N.T, mats, axes=1) @ U
    S_all = np.concatenate([Sk, -np.eye(n - 1)[None]], axis=0)  # d(S - tI)/d(z, t)
    z = np.zeros(k)
    t = float(np.linalg.eigvalsh(S0)[0]) - 1e-3 * max(1.0, float(np.abs(S0).max()))
    kappa = 1.0 / max(1e-12, abs(t))
    eye = np.eye(n - 1)
    for _ in range(max_newton):
        e, V = np.linalg.eigh(S0 + np.tensordot(z, Sk, axes=1) - t * eye)
        if e[0] <= 0:
            return None
        Wh = (V / np.sqrt(e)) @ V.T              # (S - tI)^(-1/2)
        G = Wh @ S_all @ Wh
        Gf = G.reshape(k + 1, -1)
        grad = -np.trace(G, axis1=1, axis2=2)
        hess = Gf @ Gf.T
        grad[-1] -= kappa
        den = Z_RADIUS**2 - z @ z
        grad[:k] += 2.0 * z / den
        hess[:k, :k] += 2.0 * np.eye(k) / den + 4.0 * np.outer(z, z) / den**2
        try:
            step = -np.linalg.solve(hess, grad)
        except np.linalg.LinAlgError:
            return None
        dec = float(-grad @ step)                # Newton decrement squared
        alpha = 1.0 if dec < 0.25 else 1.0 / (1.0 + np.sqrt(dec))
        z, t = z + alpha * step[:k], t + alpha * step[-1]
        if t > 0:
            return y0 + N @ z
        if dec < 1e-2:
            kappa *= 8.0
    return None
