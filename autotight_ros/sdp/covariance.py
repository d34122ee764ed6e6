"""Covariance from the certificate matrix (paper 001 Lemma 1, eq 28): Sigma = (L^T H L)^-1.

``L`` is the Jacobian of a local chart ``x = ell(xi)`` of the feasible set at the solution (paper 001
appendix B eq 35 for a pose). Our Q encodes the sum of squared *whitened* residuals
``sum e^T W e`` (W = Sigma_meas^-1), which is 2 (-log p) + const, and for that scaling L^T H L is the
Fisher information (check: 1-D case J = w (x - a)^2 gives H = Q and L^T H L = w).
"""
from __future__ import annotations

import numpy as np


def fim_covariance(H, L, rcond: float = 1e-12) -> np.ndarray:
    """(L^T H L)^-1; raises ValueError when the information matrix is not positive definite."""
    H = np.asarray(H, dtype=float)
    L = np.asarray(L, dtype=float)
    if H.ndim != 2 or H.shape[0] != H.shape[1] or L.shape[0] != H.shape[0]:
        raise ValueError(f"incompatible shapes H {H.shape}, L {L.shape}")
    info = L.T @ (0.5 * (H + H.T)) @ L
    info = 0.5 * (info + info.T)
    ev = np.linalg.eigvalsh(info)
    if not np.all(np.isfinite(ev)) or ev[0] <= rcond * max(ev[-1], 0.0) or ev[-1] <= 0:
        raise ValueError(f"information matrix L^T H L is not positive definite (eigs {ev[0]:.3g}"
                         f"..{ev[-1]:.3g})")
    cov = np.linalg.inv(info)
    return 0.5 * (cov + cov.T)
