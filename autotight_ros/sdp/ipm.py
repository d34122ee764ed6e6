"""The dense interior-point solver of the dual SDP, data fixed per constraint set.

:class:`IpmSdp` holds what does not change between poses (the non-zeros of the conditioned
constraint matrices, the Cholesky factor of their Gram matrix) and solves paper 000 eq 7/8 for
one conditioned cost ``Qn`` in one compiled call (``kernels.sdp_ipm.ipm_solve``, the one
implementation; test/ipm_oracle.py is its numpy test oracle). ``sdp.fast.FastSdpSolver`` uses
it when ``SdpSettings.solver == "ipm"`` and
falls back to Clarabel when it does not report success; the certificate
(``estimators.core.SolverCore.run_sdp``) judges its answer either way.

**Free variables eliminated.** Lifted coordinates that no constraint touches (Wahba: the
translation t, 3 of 13) enter only through Q. With ``Q_ff > 0`` (Cholesky), ``H = Q + sum y_i A_i``
is PSD iff the Schur complement ``Q' + sum y_i A_i[s, s]`` is (``Q' = Q_ss - Q_sf Q_ff^-1 Q_fs``),
so the dual of eq 8 on the ``s`` block with cost ``Q'`` has the same solutions ``y``; the primal
solution of eq 7 is ``X = T X_ss T^T`` with ``T = [I; -Q_ff^-1 Q_fs]`` (the minimiser over the
free part for fixed ``X_ss``), of the same rank and objective. The multipliers are returned as
for the full problem and ``H`` is formed in full by the caller.
"""

from __future__ import annotations

import numpy as np

from autotight_ros.kernels.sdp_ipm import (
    DIVERGED,
    MAX_ITER,
    NOT_FINITE,
    NOT_REDUCIBLE,
    NUMERICAL,
    SOLVED,
    STALLED,
    START_S,
    START_X,
    ipm_solve,
    ipm_solve_eliminated,
)
from autotight_ros.sdp.conditioning import ConstraintSet
from autotight_ros.sdp.settings import SdpSettings

#: names of the kernel's status codes (0 is success)
STATUS_NAMES = {
    SOLVED: "optimal",
    MAX_ITER: "ipm_max_iter",
    NUMERICAL: "ipm_numerical",
    DIVERGED: "ipm_diverged",
    STALLED: "ipm_stalled",
    NOT_FINITE: "ipm_nan",
    NOT_REDUCIBLE: "ipm_not_reducible",
}


class _Data:
    """Conditioned constraint matrices on one index block: dense, as non-zeros and their Gram
    matrix's Cholesky factor."""

    def __init__(self, mats: np.ndarray):
        m, n = mats.shape[0], mats.shape[1]
        self.n, self.mats = n, np.ascontiguousarray(mats)
        rows, cols, vals, ptr = [], [], [], [0]
        for M in mats:
            r, c = np.nonzero(M)
            rows.append(r)
            cols.append(c)
            vals.append(M[r, c])
            ptr.append(ptr[-1] + len(r))
        self.ptr = np.array(ptr, dtype=np.int64)
        self.ri = np.concatenate(rows).astype(np.int64)
        self.ci = np.concatenate(cols).astype(np.int64)
        self.vv = np.concatenate(vals).astype(float)
        flat = mats.reshape(m, n * n)
        # the constraints are independent (ConstraintSet drops dependent ones): Gram matrix PD
        self.Lg = np.linalg.cholesky(flat @ flat.T)


class IpmSdp:
    """Primal-dual IPM for ``min <Qn, X> s.t. <M_0, X> = 1, <M_i, X> = 0, X >= 0`` (eq 7) and its
    dual (eq 8), ``M_i`` the conditioned matrices of a :class:`ConstraintSet`."""

    def __init__(self, constraints: ConstraintSet, settings: SdpSettings):
        mats = np.asarray(constraints.mats, dtype=float)
        self.n, self.m, self.settings = constraints.n, mats.shape[0], settings
        self.b = np.zeros(self.m)
        self.b[0] = 1.0
        touched = np.any(mats != 0.0, axis=(0, 2))
        self.s = np.flatnonzero(touched).astype(np.int64)
        self.f = np.flatnonzero(~touched).astype(np.int64)
        self.full = _Data(mats)
        self.block = _Data(mats[:, self.s][:, :, self.s]) if len(self.f) else None

    def _tols(self):
        st = self.settings
        return st.tol_gap_abs, st.tol_gap_rel, st.tol_feas, st.max_iter

    def _full(self, Qn):
        d = self.full
        X, y, _, code, it = ipm_solve(
            Qn, d.ptr, d.ri, d.ci, d.vv, self.b, d.Lg, START_X, START_S, *self._tols()
        )
        return X, y, code, it

    def _eliminated(self, Qn):
        d = self.block
        assert d is not None  # built whenever there are fixed (untouched) entries
        return ipm_solve_eliminated(
            Qn,
            self.s,
            self.f,
            d.ptr,
            d.ri,
            d.ci,
            d.vv,
            self.b,
            d.Lg,
            START_X,
            START_S,
            *self._tols(),
        )

    def solve(self, Qn: np.ndarray):
        """(X, y_std, status, iterations) for the conditioned cost ``Qn``; ``status`` is
        ``"optimal"`` on success, else an ``ipm_*`` name (:data:`STATUS_NAMES`).
        ``y_std`` are the multipliers of ``sum y_i M_i + S = Qn`` (so ``-y_std`` are the
        ``(rho, lam)`` of ``H = Qn + sum (-y_i) M_i``). Free coordinates are eliminated when
        ``Q_ff`` is positive definite, else the full problem is solved."""
        Qn = np.ascontiguousarray(Qn, dtype=float)
        code = NOT_REDUCIBLE
        if self.block is not None:
            X, y, code, it = self._eliminated(Qn)
        if code == NOT_REDUCIBLE:
            X, y, code, it = self._full(Qn)
        return X, y, STATUS_NAMES[int(code)], int(it)

    @staticmethod
    def succeeded(status: str) -> bool:
        return status == STATUS_NAMES[SOLVED]
