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
        n, k = len(x), N.shape[1]
        self.U = orthonormal_complement(x)
        # symmetric to round-off (eigh reads one triangle)
        self._setup(self.U.T @ H0 @ self.U, N, (N.T @ mats_flat).reshape(k * n, n), self.U)

    @classmethod
    def from_compressed(cls, S0: np.ndarray, N: np.ndarray, Sk_rows: np.ndarray) -> "FamilySearch":
        """Search from precomputed compressed data: ``S0 = U^T H0 U`` and ``Sk_rows`` the k
        matrices ``U^T (sum_j N_ji M_j) U`` stacked as rows (k*(n-1), n-1) (RotationFrame)."""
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
        self.compressed_eigh = small_linalg.eigh(S0)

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
                if self._basis is not None:    # family directions compressed onto U, once
                    rows = _compress(rows, self._basis, k).reshape(k * n1, n1)
                    self._rows, self._basis = rows, None
                S = self.S0 + (z @ rows.reshape(k, -1)).reshape(n1, n1)
                S[diag_s, diag_s] -= t
                e, basis = small_linalg.eigh(0.5 * (S + S.T))
            if e[0] <= 0:
                return
            # with L = V diag(e^-1/2) (V: eigenvectors of S(z) - tI), G_i = L^T S_i L and
            # G_t = -diag(1/e): gradient -tr(G_.) (- kappa for t), Hessian <G_i, G_j>
            d2 = 1.0 / e
            G[:k] = _compress(rows, basis * np.sqrt(d2), k).reshape(k, -1)
            G[k, ::n1 + 1] = -d2
            hess = G @ G.T
            grad = -G[:, ::n1 + 1].sum(axis=1)
            grad[k] -= kappa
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


#: an equivariance check residual (relative) above this rejects the rotation frame
FRAME_TOL = 1e-9
#: rotations used to check that the span of the constraints is invariant under C -> R C
_CHECK_ROTVECS = ((0.3, -0.5, 0.7), (-1.1, 0.2, 0.4))


class RotationFrame:
    """Pose-independent family data of a rotation-equivariant constraint set (Wahba).

    Layout ``x = [vec(C) (column-major), u (free), h]``: the constraints involve only vec(C) and
    h, never u (t for Wahba), and their span is invariant under ``C -> R C`` (true for the full
    degree-2 ideal of SO(3), e.g. eq 25 plus the redundant/learned constraints of paper 000).
    Then with ``T = [[blkdiag(C, C, C), 0, 0], [0, I, u], [0, 0, 1]]`` (``T x0 = x`` for
    ``x0 = [vec(I), 0, 1]``) the congruence ``H' = T^T H T`` maps the family of multipliers at x
    onto the family at the fixed x0, whose pseudo-inverse, null space, complement and compressed
    family directions are computed once here. Per pose only the rotated Schur complement of Q
    (u eliminated, :meth:`search`) is new.

    Only *candidates* come from here (mapped back with :meth:`to_original`); the certifier
    evaluates every one in the original frame with the sound bound, so a wrong frame could only
    cost time, never a false certificate. :meth:`detect` returns None for any other layout.
    """

    def __init__(self, mats: np.ndarray, x0: np.ndarray, P0: np.ndarray, N0: np.ndarray,
                 span_pinv: np.ndarray):
        m, n, _ = mats.shape
        self.n, self.x0, self.P0, self.N0 = n, x0, P0, N0
        self._mats_flat = mats.reshape(m, n * n)
        self._span_pinv = span_pinv                 # y = span_pinv @ vec(sum_k y_k M_k)
        # complement of x0 within the constrained coordinates r = (vec C, h), embedded in R^n
        r = np.r_[0:9, n - 1]
        Ur = np.zeros((n, 9))
        Ur[r] = orthonormal_complement(x0[r])
        self.Ur = Ur
        k = N0.shape[1]
        Mc = np.einsum("ia,kij,jb->kab", Ur, mats, Ur).reshape(m, 81)
        self._Mc = Mc
        self._Sk_rows = (N0.T @ Mc).reshape(k * 9, 9)
        self._R = np.eye(n)
        self._R[:9, :9] = 0.0

    @classmethod
    def detect(cls, mats: np.ndarray, b: np.ndarray, lstsq_rcond: float):
        """The frame of a constraint set ``<M_k, x x^T> = b_k`` (m, n, n), or None when the layout
        or the invariance does not hold (checked numerically on two fixed rotations)."""
        m, n, _ = mats.shape
        if n < 10:
            return None
        free = slice(9, n - 1)
        scale = float(np.abs(mats).max())
        if scale == 0 or (n > 10 and max(float(np.abs(mats[:, free, :]).max()),
                                         float(np.abs(mats[:, :, free]).max())) > 0.0):
            return None
        x0 = np.zeros(n)
        x0[[0, 4, 8, n - 1]] = 1.0
        MX0 = mats @ x0                                         # (m, n): row k = M_k x0
        if float(np.abs(MX0 @ x0 - b).max()) > FRAME_TOL:      # x0 must be feasible
            return None
        flat = mats.reshape(m, n * n)
        u, s, vt = np.linalg.svd(flat.T, full_matrices=False)
        if s[-1] <= 1e-9 * s[0]:
            return None                                         # not linearly independent
        span_pinv = (vt.T / s) @ u.T                            # (m, n*n)
        from autotight_ros.geometry.so3 import exp_so3
        for phi in _CHECK_ROTVECS:
            Rb = _frame_rotation(exp_so3(np.array(phi)), n)
            moved = (Rb.T @ mats @ Rb).reshape(m, n * n)
            resid = moved - (moved @ span_pinv.T) @ flat
            if float(np.abs(resid).max()) > FRAME_TOL * scale:
                return None
        u, s, vt = np.linalg.svd(MX0.T)                         # (n, m)
        r = int(np.count_nonzero(s > lstsq_rcond * s[0]))
        if r != int(np.count_nonzero(s > NULL_RTOL * s[0])) or r == 0:
            return None                                         # rank ambiguous at x0
        P0 = vt[:r].T @ (u[:, :r].T / s[:r, None])              # min-norm solve at x0
        return cls(mats, x0, P0, np.ascontiguousarray(vt[r:].T), span_pinv)

    def search(self, Qn: np.ndarray, x: np.ndarray):
        """(FamilySearch at x0, canonical min-norm multipliers y0', R) for the candidate x, or
        None when x is not of the layout (h != 1) or Q_uu is not positive definite.

        The free coordinates are eliminated first: with ``Q_s = Q - Q_:u Q_uu^-1 Q_u:`` (its u
        rows and columns vanish) ``H >= 0`` iff ``Q_uu > 0`` and the constrained block of
        ``H_s = Q_s + sum y_k M_k`` is PSD, because the constraints do not touch u (Schur
        complement). The search then runs on the 9x9 ``S(z) = (R U_r)^T H_s (R U_r)``, U_r the
        complement of x0 within (vec C, h), R = blkdiag(C, C, C, I, 1); the shear of T drops out
        of the Schur complement."""
        n = self.n
        if abs(float(x[-1]) - 1.0) > 1e-9:
            return None
        Qs = Qn
        if n > 10:
            X, ok = small_linalg.spd_solve(Qn[9:n - 1, 9:n - 1], Qn[9:n - 1, :])
            if not ok:
                return None
            Qs = Qn - Qn[:, 9:n - 1] @ X
        D = x[:9].reshape(3, 3).T                               # columns c_1, c_2, c_3
        R = self._R.copy()
        R[0:3, 0:3] = D
        R[3:6, 3:6] = D
        R[6:9, 6:9] = D
        W = R @ self.Ur
        y0 = self.P0 @ -(R.T @ (Qs @ x))                        # b' = -R^T Q_s x = -Q_s' x0
        S0 = W.T @ Qs @ W + (y0 @ self._Mc).reshape(9, 9)
        return FamilySearch.from_compressed(S0, self.N0, self._Sk_rows), y0, R

    def to_original(self, yc: np.ndarray, R: np.ndarray) -> np.ndarray:
        """Multipliers at x of canonical ones: ``sum y_k M_k = R (sum yc_k M_k) R^T`` (the shear
        of T does not act on the constraints, which do not touch u)."""
        n = self.n
        Ml = (yc @ self._mats_flat).reshape(n, n)
        return self._span_pinv @ (R @ Ml @ R.T).reshape(n * n)


def _frame_rotation(R: np.ndarray, n: int) -> np.ndarray:
    """blkdiag(R, R, R, I) (n x n): C -> R C on column-major vec(C), identity elsewhere."""
    out = np.eye(n)
    for j in range(3):
        out[3 * j:3 * j + 3, 3 * j:3 * j + 3] = R
    return out
