"""Small linear-algebra helpers shared by problems and learning.

``vech`` follows the SDP-solver (svec) convention: the upper triangle is stacked row by row
(``(0,0), (0,1), ..., (0,n-1), (1,1), (1,2), ...``) and the off-diagonal entries are multiplied by
``sqrt(2)``, so that ``<A, B> = trace(A^T B) = vech(A) . vech(B)`` for symmetric ``A, B``.
Paper 000 (section III, notation) instead divides the *diagonal* by ``sqrt(2)``; that variant is
ours divided by ``sqrt(2)`` and gives ``<A, B> / 2``, so both have the same null spaces (only the
overall factor differs).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

SQRT2 = float(np.sqrt(2.0))


def vech_size(n: int) -> int:
    """Length of vech of an n x n symmetric matrix."""
    return n * (n + 1) // 2


def _n_from_vech_size(m: int) -> int:
    n = int(round((np.sqrt(8 * m + 1) - 1) / 2))
    if vech_size(n) != m:
        raise ValueError(f"{m} is not a triangular number n(n+1)/2")
    return n


def vech_indices(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the upper triangle in vech order (row by row)."""
    return np.triu_indices(n)


def vech(A) -> np.ndarray:
    """Half-vectorization with off-diagonals scaled by sqrt(2) (see module docstring).

    Accepts a dense or scipy-sparse square matrix; only the symmetric part is used.
    """
    A = A.toarray() if sp.issparse(A) else np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"vech needs a square matrix, got shape {A.shape}")
    A = 0.5 * (A + A.T)
    rows, cols = vech_indices(A.shape[0])
    scale = np.where(rows == cols, 1.0, SQRT2)
    return A[rows, cols] * scale


def vech_inv(v) -> np.ndarray:
    """Inverse of :func:`vech`: the symmetric matrix whose vech is ``v``."""
    v = np.asarray(v, dtype=float).reshape(-1)
    n = _n_from_vech_size(len(v))
    rows, cols = vech_indices(n)
    scale = np.where(rows == cols, 1.0, 1.0 / SQRT2)
    A = np.zeros((n, n))
    A[rows, cols] = v * scale
    A[cols, rows] = v * scale
    return A


def sym_csr(entries: dict[tuple[int, int], float], n: int) -> sp.csr_matrix:
    """Symmetric sparse matrix from upper/lower entries {(i, j): value}.

    An off-diagonal entry (i, j) is placed at (i, j) and (j, i) with value/2 each, so that
    ``x^T A x`` contains ``value * x_i * x_j``; a diagonal entry contributes ``value * x_i^2``.
    Repeated keys add up.
    """
    rows, cols, vals = [], [], []
    for (i, j), v in entries.items():
        if v == 0.0:
            continue
        if i == j:
            rows.append(i), cols.append(i), vals.append(v)
        else:
            rows += [i, j]
            cols += [j, i]
            vals += [0.5 * v, 0.5 * v]
    return sp.csr_matrix((vals, (rows, cols)), shape=(n, n))


def linearly_independent_subset(mats, tol: float = 1e-10) -> list[int]:
    """Indices of a maximal linearly independent subset of symmetric matrices (in input order).

    Greedy: a matrix is kept when its vech is not in the span of the kept ones (relative
    residual > tol). Used to drop exactly dependent constraints (e.g. paper 001 eq 25c) before
    handing a constraint set to an interior-point solver.
    """
    kept: list[int] = []
    basis = np.zeros((0, 0))
    for k, A in enumerate(mats):
        a = vech(A)
        norm = np.linalg.norm(a)
        if norm == 0.0:
            continue
        a = a / norm
        if basis.size:
            a = a - basis.T @ (basis @ a)
            a = a - basis.T @ (basis @ a)  # re-orthogonalise (classical Gram-Schmidt twice)
        r = np.linalg.norm(a)
        if r > tol:
            kept.append(k)
            basis = (a / r)[None, :] if basis.size == 0 else np.vstack([basis, a / r])
    return kept
