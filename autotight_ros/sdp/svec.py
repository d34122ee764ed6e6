"""Column-wise upper-triangular svec, the PSD-cone convention of Clarabel (PSDTriangleConeT).

Order ``(0,0), (0,1), (1,1), (0,2), (1,2), (2,2), ...`` (upper triangle, column by column) with the
off-diagonal entries multiplied by sqrt(2), so that ``<A, B> = svec(A) . svec(B)``. This differs
only in ordering from ``autotight_ros.linalg.vech`` (row-wise), which is used for learning.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
import scipy.sparse as sp

SQRT2 = float(np.sqrt(2.0))


@lru_cache(maxsize=64)
def svec_layout(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rows, cols, scale) of the svec entries of an n x n symmetric matrix."""
    cols, rows = np.triu_indices(n)  # lower triangle by rows == upper triangle by columns
    rows, cols = cols.copy(), rows.copy()
    order = np.lexsort((rows, cols))
    rows, cols = rows[order], cols[order]
    scale = np.where(rows == cols, 1.0, SQRT2)
    for arr in (rows, cols, scale):
        arr.setflags(write=False)
    return rows, cols, scale


def svec(M) -> np.ndarray:
    """svec of a (dense or sparse) symmetric matrix; the symmetric part is used."""
    M = M.toarray() if sp.issparse(M) else np.asarray(M, dtype=float)
    if M.ndim != 2 or M.shape[0] != M.shape[1]:
        raise ValueError(f"svec needs a square matrix, got shape {M.shape}")
    rows, cols, scale = svec_layout(M.shape[0])
    return 0.5 * (M[rows, cols] + M[cols, rows]) * scale


def smat(v, n: int) -> np.ndarray:
    """Inverse of :func:`svec`."""
    v = np.asarray(v, dtype=float).reshape(-1)
    rows, cols, scale = svec_layout(n)
    if len(v) != len(rows):
        raise ValueError(f"svec of a {n}x{n} matrix has {len(rows)} entries, got {len(v)}")
    M = np.empty((n, n))
    M[rows, cols] = v / scale
    M[cols, rows] = v / scale
    return M
