"""Which implementation runs the per-pose numeric kernels: ``AUTOTIGHT_BACKEND=numba|numpy``.

``numba`` (default when numba imports): the kernels of this package, compiled on first use with
``cache=True`` (machine code kept on disk, so only the first process after an install compiles;
see docs/performance.md, "Compiled hot path"). ``numpy``: the original numpy/LAPACK code of the
callers runs instead and the kernels are never compiled. Both give the same decisions (checked by
test/test_kernels.py and the soundness run); numbers agree to round-off.

The variable is read once, at import. An unknown value is an error, not a silent fallback.
"""
from __future__ import annotations

import os

CHOICES = ("numba", "numpy")


def _resolve() -> tuple[str, str]:
    wanted = os.environ.get("AUTOTIGHT_BACKEND", "").strip().lower() or "numba"
    if wanted not in CHOICES:
        raise ValueError(f"AUTOTIGHT_BACKEND={wanted!r}: must be one of {CHOICES}")
    if wanted == "numba":
        try:
            import numba  # noqa: F401
        except ImportError as exc:  # numpy path: same decisions, slower (docs/performance.md)
            return "numpy", f"numba not importable ({exc}); numpy fallback"
    return wanted, ""


BACKEND, NOTE = _resolve()
COMPILED = BACKEND == "numba"


def njit(fn):
    """``numba.njit(cache=True)`` of ``fn`` under the numba backend; ``fn`` itself otherwise."""
    if not COMPILED:
        return fn
    import numba
    return numba.njit(cache=True, nogil=True)(fn)
