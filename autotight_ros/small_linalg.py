"""LAPACK calls for the tiny dense matrices of the per-pose hot path (3x3 .. 21x21).

``numpy.linalg`` spends 3-8 us per call on tiny matrices in its Python wrapper (type promotion,
error-state contexts), more than LAPACK needs for the factorisation itself; these wrappers call
the same LAPACK routines (``?posv``, ``?syevd``, ``?gesdd``, ``?gesv``) through
``scipy.linalg.lapack`` directly and turn a non-zero ``info`` into ``numpy.linalg.LinAlgError``.
Measured on this machine: solve 6x6 4.2 -> 1.1 us, Cholesky test + solve 7.8 -> 1.1 us,
eigenvalues 13x13 10.4 -> 7.6 us, SVD 3x3 8.8 -> 3.4 us (docs/performance.md).
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

LinAlgError = np.linalg.LinAlgError


def spd_solve(A: np.ndarray, b: np.ndarray):
    """(x, True) solving ``A x = b`` by Cholesky when the symmetric A is positive definite,
    (None, False) when the factorisation fails (A not numerically positive definite)."""
    _, x, info = lapack.dposv(A, b)
    if info != 0:
        return None, False
    return x, True


def solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``A x = b`` by LU with partial pivoting; LinAlgError when A is exactly singular."""
    _, _, x, info = lapack.dgesv(A, b)
    if info != 0:
        raise LinAlgError(f"singular matrix (dgesv info {info})")
    return x


def eigvalsh(A: np.ndarray) -> np.ndarray:
    """Eigenvalues (ascending) of the symmetric A (the routine numpy.linalg.eigvalsh uses)."""
    w, _, info = lapack.dsyevd(A, compute_v=0, lower=1)
    if info != 0:
        raise LinAlgError(f"eigenvalue iteration did not converge (dsyevd info {info})")
    return w


def eigh(A: np.ndarray):
    """(eigenvalues ascending, eigenvectors as columns) of the symmetric A."""
    w, v, info = lapack.dsyevd(A, compute_v=1, lower=1)
    if info != 0:
        raise LinAlgError(f"eigenvalue iteration did not converge (dsyevd info {info})")
    return w, v


def svd(A: np.ndarray, full_matrices: bool = True):
    """(U, s, Vt) of A as numpy.linalg.svd (divide and conquer ``?gesdd``)."""
    u, s, vt, info = lapack.dgesdd(A, compute_uv=1, full_matrices=int(full_matrices))
    if info != 0:
        raise LinAlgError(f"SVD did not converge (dgesdd info {info})")
    return u, s, vt


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """Nearest rotation (Frobenius) to a finite 3x3 matrix, det +1 (as geometry.so3.project_so3)."""
    U, _, Vt = svd(M)
    R = U @ Vt
    if det3(R) < 0:
        U = U.copy()
        U[:, 2] = -U[:, 2]
        R = U @ Vt
    return R


def det3(A: np.ndarray) -> float:
    """Determinant of a 3x3 matrix by cofactors (scalar arithmetic, no LU call)."""
    (a, b, c), (d, e, f), (g, h, i) = A.tolist()
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
