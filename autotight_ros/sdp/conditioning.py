"""Numerical conditioning of an SDP instance shared by both solve paths.

Q is divided by its Frobenius norm and each constraint matrix by its own, exactly linearly
dependent constraints (e.g. within paper 001 eq 25c) are dropped so that the dual multipliers are
well defined (LICQ, paper 001 footnote 8). Dropped constraints get multiplier 0, which leaves
H(rho, lam) unchanged. Multipliers are mapped back to the caller's units.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from autotight_ros.linalg.prune import linearly_independent_subset


def as_dense(M) -> np.ndarray:
    M = M.toarray() if sp.issparse(M) else np.asarray(M, dtype=float)
    return 0.5 * (M + M.T)


@dataclass
class ConstraintSet:
    """A0 and the independent, unit-norm constraint matrices with their original scales."""

    n: int
    mats: np.ndarray  # (1 + k, n, n): A0 / |A0|, then kept A_i / |A_i|
    norms: np.ndarray  # (1 + k,) Frobenius norms used for the scaling
    kept: np.ndarray  # indices (into the caller's As) of the kept constraints
    n_input: int  # len(As) given by the caller

    @classmethod
    def build(cls, A0, As) -> ConstraintSet:
        A0 = as_dense(A0)
        n = A0.shape[0]
        if A0.shape != (n, n):
            raise ValueError("A0 must be square")
        dense = [as_dense(A) for A in As]
        for k, A in enumerate(dense):
            if A.shape != (n, n):
                raise ValueError(f"constraint {k} has shape {A.shape}, expected {(n, n)}")
            if not np.all(np.isfinite(A)):
                raise ValueError(f"constraint {k} has non-finite entries")
        order = linearly_independent_subset([A0] + dense, tol=1e-9)
        if not order or order[0] != 0:
            raise ValueError("A0 must be non-zero")
        kept = np.array([i - 1 for i in order[1:]], dtype=int)
        unscaled = [A0] + [dense[i] for i in kept]
        norms = np.array([np.linalg.norm(M) for M in unscaled])
        mats = np.array([M / s for M, s in zip(unscaled, norms)])
        return cls(n=n, mats=mats, norms=norms, kept=kept, n_input=len(dense))

    def multipliers(self, y, q_scale: float) -> tuple[float, np.ndarray]:
        """(rho, lam) in the caller's units from solver multipliers y of the conditioned problem."""
        y = np.asarray(y, dtype=float) * q_scale / self.norms
        if self.keeps_all:  # every constraint kept, in order: lam is y[1:] as it stands
            return float(y[0]), y[1:]
        lam = np.zeros(self.n_input)
        lam[self.kept] = y[1:]
        return float(y[0]), lam

    @cached_property
    def keeps_all(self) -> bool:
        """Every constraint kept, in order (lam is y[1:] as it stands)."""
        k = np.asarray(self.kept)
        return bool(len(k) == self.n_input and np.array_equal(k, np.arange(self.n_input)))

    def certificate_matrix(self, Q, y_scaled) -> np.ndarray:
        """H = Q/q + sum_i y_i M_i in the conditioned units (one (k,) x (k, n^2) product, what
        ``np.tensordot(y, mats, axes=1)`` computes, without its Python overhead)."""
        k = len(self.mats)
        return Q + np.dot(np.asarray(y_scaled, dtype=float), self.mats.reshape(k, -1)).reshape(
            self.n, self.n
        )


def q_scale_of(Q) -> float:
    """Frobenius norm of Q, or 1 when Q is zero (a degenerate, uninformative cost)."""
    s = float(np.linalg.norm(Q))
    if not np.isfinite(s):
        raise ValueError("Q has non-finite entries")
    return s if s > 0 else 1.0
