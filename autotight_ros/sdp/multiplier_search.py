"""Cheap search of the affine family of valid multipliers (no SDP solver call).

With redundant constraints the solutions of ``H(y) x_hat = 0`` form an affine family
``y = y0 + N z`` (N spans the null space of ``[M_0 x_hat, M_1 x_hat, ...]``). On the complement of
x_hat, ``S(z) = U^T H(y0 + N z) U`` (U orthonormal, ``U^T x_hat = 0``) must be PSD. We maximise
``t`` subject to ``S(z) - t I >= 0`` with damped Newton steps on the log-det barrier
``-kappa t - log det(S(z) - t I) - log(R^2 - |z|^2)``, started strictly feasible at
``z = 0, t < lambda_min(S(0))``. Every iterate is handed to the certifier, which stops at the
first certified one (:func:`search_multipliers`: the first with ``lambda_min(S(z)) > 0``).
``kappa = (n-1)/|t_0|`` puts the central-path offset ``(n-1)/kappa`` at ~``|t_0|`` (step counts:
docs/performance.md, item 7). This is a standard barrier method for a tiny SDP (k + 1 variables,
one (n-1)x(n-1) cone), written out because Clarabel's per-call overhead dominates at this size. The result is only a *candidate*: soundness comes from
re-evaluating the lower bound with the returned multipliers (certificate.py).
"""

from __future__ import annotations

import math

import numpy as np

from autotight_ros.linalg import lapack
from autotight_ros.linalg.householder import orthonormal_complement

MAX_NEWTON = 40  # Newton steps (on Wahba with eq 25 the first step suffices in practice)
Z_RADIUS = 1e3  # |z| <= R keeps the barrier problem bounded
NULL_RTOL = 1e-10  # singular values below this (relative) span the null space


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
        n, k = len(x), N.shape[1]
        U = orthonormal_complement(x)
        self.U: np.ndarray | None = U  # None: built from compressed data
        # symmetric to round-off (eigh reads one triangle)
        self._setup(U.T @ H0 @ U, N, (N.T @ mats_flat).reshape(k * n, n), U)

    @classmethod
    def from_compressed(cls, S0: np.ndarray, N: np.ndarray, Sk_rows: np.ndarray) -> FamilySearch:
        """Search from precomputed compressed data: ``S0 = U^T H0 U`` and ``Sk_rows`` the k
        matrices ``U^T (sum_j N_ji M_j) U`` stacked as rows (k*(n-1), n-1) (e.g. from the
        problem's certificate frame, problems/wahba_frame.py)."""
        obj = cls.__new__(cls)
        obj.U = None
        obj._setup(S0, N, Sk_rows, None)
        return obj

    def _setup(self, S0, N, rows, basis) -> None:
        """``rows`` (k*p, p): the family directions; ``basis`` (p, n-1) compresses them onto the
        complement of x (None: they are compressed already)."""
        self.n1, self.k = S0.shape[0], N.shape[1]
        self.N, self.S0 = N, S0
        self._rows, self._basis = rows, basis
        self.compressed_eigh = lapack.eigh(S0)

    def candidates(self, max_newton: int = MAX_NEWTON):
        n1, k = self.n1, self.k
        if k == 0:
            return
        e, basis = self.compressed_eigh
        if self._basis is not None:
            basis = self._basis @ basis
        rows = self._rows
        z = np.zeros(k)
        t = float(e[0]) - 1e-3 * max(1.0, float(np.abs(self.S0).max()))
        e = e - t
        # on the central path t lags max lambda_min by ~(n-1)/kappa: start that offset at ~|t|
        kappa = n1 / max(1e-12, abs(t))
        eye_k, diag_k, diag_s = np.eye(k), np.arange(k), np.arange(n1)
        G = np.zeros((k + 1, n1 * n1))
        for it in range(max_newton):
            if it > 0:
                if self._basis is not None:  # family directions compressed onto U, once
                    rows = _compress(rows, self._basis, k).reshape(k * n1, n1)
                    self._rows, self._basis = rows, None
                S = self.S0 + (z @ rows.reshape(k, -1)).reshape(n1, n1)
                S[diag_s, diag_s] -= t
                e, basis = lapack.eigh(0.5 * (S + S.T))
            if e[0] <= 0:
                return
            # with L = V diag(e^-1/2) (V: eigenvectors of S(z) - tI), G_i = L^T S_i L and
            # G_t = -diag(1/e): gradient -tr(G_.) (- kappa for t), Hessian <G_i, G_j>
            d2 = 1.0 / e
            G[:k] = _compress(rows, basis * np.sqrt(d2), k).reshape(k, -1)
            G[k, :: n1 + 1] = -d2
            hess = G @ G.T
            grad = -G[:, :: n1 + 1].sum(axis=1)
            grad[k] -= kappa
            if it == 0:  # z = 0: the radius barrier adds 2 I / R^2 to the Hessian only
                hess[diag_k, diag_k] += 2.0 / Z_RADIUS**2
            else:
                den = Z_RADIUS**2 - float(z @ z)
                grad[:k] += 2.0 * z / den
                hess[:k, :k] += 2.0 * eye_k / den + 4.0 * np.outer(z, z) / den**2
            try:
                step = -lapack.solve(hess, grad)
            except np.linalg.LinAlgError:
                return
            dec = float(-grad @ step)  # Newton decrement squared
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


def search_multipliers(
    H0: np.ndarray,
    x: np.ndarray,
    N: np.ndarray,
    mats_flat: np.ndarray,
    max_newton: int = MAX_NEWTON,
) -> np.ndarray | None:
    """First change of multipliers ``N z`` with ``lambda_min(U^T H(y0 + N z) U) > 0``, or None."""
    search = FamilySearch(H0, x, N, mats_flat)
    U = search.U
    if U is None:  # built from x above, so never None here
        raise RuntimeError("FamilySearch without its basis")
    n = len(x)
    for dz in search.candidates(max_newton):
        H = H0 + (dz @ mats_flat).reshape(n, n)
        S = U.T @ H @ U
        if lapack.eigvalsh(0.5 * (S + S.T))[0] > 0:
            return dz
    return None
