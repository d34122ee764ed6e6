"""Cheap search of the affine family of valid multipliers (no SDP solver call).

With redundant constraints the solutions of ``H(y) x_hat = 0`` form an affine family
``y = y0 + N z`` (N spans the null space of ``[M_0 x_hat, M_1 x_hat, ...]``). On the complement of
x_hat, ``S(z) = U^T H(y0 + N z) U`` (U orthonormal, ``U^T x_hat = 0``) must be PSD. We maximise
``t`` subject to ``S(z) - t I >= 0`` with damped Newton steps on the log-det barrier
``-kappa t - log det(S(z) - t I) - log(R^2 - |z|^2)``, started strictly feasible at
``z = 0, t < lambda_min(S(0))``. Every iterate is handed to the certifier, which stops at the
first certified one (:func:`search_multipliers`: the first with ``lambda_min(S(z)) > 0``). With
``kappa = (n-1)/|t_0|`` the first Newton step sufficed on every benchmark pose (130 poses,
10-100 landmarks; with ``kappa = 1/|t_0|`` and a stop on ``t > 0`` it took 18 steps on average).
This is a standard barrier method for a tiny SDP (k + 1 variables, one (n-1)x(n-1) cone) written out because Clarabel's per-call
overhead (~1 ms) dominates at this size. The result is only a *candidate*: soundness comes from
re-evaluating the lower bound with the returned multipliers (certificate.py).
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

from autotight_ros import small_linalg

MAX_NEWTON = 40          # Newton steps (on Wahba with eq 25 the first step suffices in practice)
Z_RADIUS = 1e3           # |z| <= R keeps the barrier problem bounded
NULL_RTOL = 1e-10        # singular values below this (relative) span the null space


def orthonormal_complement(x: np.ndarray) -> np.ndarray:
    """U (n, n-1) with orthonormal columns and U^T x = 0: columns 2..n of the Householder
    reflector that maps e_1 to -sign(x_1) x / |x| (no QR call)."""
    n = len(x)
    v = x / math.sqrt(float(x @ x))
    w = v.copy()
    w[0] += 1.0 if v[0] >= 0 else -1.0
    P = np.eye(n) - (w[:, None] * w) * (2.0 / float(w @ w))
    return P[:, 1:]


class FamilySearch:
    """Barrier-Newton search over ``y0 + N z`` (see the module docstring).

    ``H0 = H(y0)`` (n, n); ``N`` (m, k) spans the null space of ``[M_k x]^T`` (every ``y0 + N z``
    solves ``H x = 0`` as well as y0 does); ``mats_flat`` (m, n*n) the constraint matrices.
    ``compressed_eigh`` is the eigen-decomposition of ``S(0) = U^T H0 U``, computed once and
    shared with the caller (its smallest eigenvalue bounds lambda_min(H0) from above by
    interlacing). :meth:`candidates` yields multiplier changes ``N z`` after every Newton step;
    the caller evaluates each (soundly) and stops at the first certified one.
    """

    def __init__(self, H0: np.ndarray, x: np.ndarray, N: np.ndarray, mats_flat: np.ndarray):
        self.n, self.k = len(x), N.shape[1]
        self.N, self.mats_flat = N, mats_flat
        self.U = orthonormal_complement(x)
        self.S0 = self.U.T @ H0 @ self.U      # symmetric to round-off (eigh reads one triangle)
        self.compressed_eigh = small_linalg.eigh(self.S0)

    def candidates(self, max_newton: int = MAX_NEWTON):
        n, n1, k = self.n, self.n - 1, self.k
        if k == 0:
            return
        e, V = self.compressed_eigh
        # work in the eigenbasis of the current S(z) - tI, where it is diagonal: with
        # d = e^(-1/2), G_i = Wh S_i Wh has entries S_i[a, b] d_a d_b and G_t = -diag(d^2)
        Ub = self.U @ V
        Sk = _compress((self.N.T @ self.mats_flat).reshape(k * n, n), Ub, k)  # (k, n1, n1)
        z = np.zeros(k)
        t = float(e[0]) - 1e-3 * max(1.0, float(np.abs(self.S0).max()))
        e = e - t
        # on the central path t lags max lambda_min by ~(n-1)/kappa: start that offset at ~|t|
        kappa = n1 / max(1e-12, abs(t))
        eye_k, diag_k = np.eye(k), np.arange(k)
        Sk_base, basis = Sk, None      # Sk in the eigenbasis of S(0); basis: rotation since then
        for it in range(max_newton):
            if it > 0:
                S = (np.diag(self.compressed_eigh[0] - t)
                     + (z @ Sk_base.reshape(k, -1)).reshape(n1, n1))
                e, basis = small_linalg.eigh(0.5 * (S + S.T))
                Sk = _compress(Sk_base.reshape(k * n1, n1), basis, k)
            if e[0] <= 0:
                return
            d2 = 1.0 / e
            d = np.sqrt(d2)
            d4 = d2 * d2
            Gz = (Sk * (d[:, None] * d)).reshape(k, -1)
            diag = Sk.reshape(k, -1)[:, ::n1 + 1]
            hess = np.empty((k + 1, k + 1))
            hess[:k, :k] = Gz @ Gz.T
            hess[:k, k] = hess[k, :k] = -(diag @ d4)
            hess[k, k] = d4.sum()
            grad = np.empty(k + 1)
            grad[:k] = -(diag @ d2)
            grad[k] = d2.sum() - kappa
            if it == 0:  # z = 0: the radius barrier adds 2 I / R^2 to the Hessian only
                hess[diag_k, diag_k] += 2.0 / Z_RADIUS**2
            else:
                den = Z_RADIUS**2 - float(z @ z)
                grad[:k] += 2.0 * z / den
                hess[:k, :k] += 2.0 * eye_k / den + 4.0 * np.outer(z, z) / den**2
            try:
                step = -small_linalg.solve(hess, grad)
            except np.linalg.LinAlgError:
                return
            dec = float(-grad @ step)                # Newton decrement squared
            alpha = 1.0 if dec < 0.25 else 1.0 / (1.0 + math.sqrt(dec))
            z, t = z + alpha * step[:k], t + alpha * step[-1]
            yield self.N @ z
            if dec < 1e-2:
                kappa *= 8.0


def _compress(M_rows: np.ndarray, B: np.ndarray, k: int) -> np.ndarray:
    """B^T M_i B for k symmetric matrices stacked as rows (k*p, p), as two 2-D products:
    A = [M_i B] stacked, then B^T M_i B = (M_i B)^T B."""
    p, q = B.shape
    A = (M_rows @ B).reshape(k, p, q).transpose(0, 2, 1).reshape(k * q, p)
    return (A @ B).reshape(k, q, q)


def search_multipliers(H0: np.ndarray, x: np.ndarray, N: np.ndarray, mats_flat: np.ndarray,
                       max_newton: int = MAX_NEWTON) -> Optional[np.ndarray]:
    """First change of multipliers ``N z`` with ``lambda_min(U^T H(y0 + N z) U) > 0``, or None."""
    search = FamilySearch(H0, x, N, mats_flat)
    n = len(x)
    for dz in search.candidates(max_newton):
        H = H0 + (dz @ mats_flat).reshape(n, n)
        S = search.U.T @ H @ search.U
        if small_linalg.eigvalsh(0.5 * (S + S.T))[0] > 0:
            return dz
    return None
