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
import sys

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


def kernel_cache_dir() -> str:
    """Where the compiled kernels are kept: ``AUTOTIGHT_KERNEL_CACHE``, else
    ``<sys.prefix>/var/cache/autotight_ros/numba-<version>`` (the venv: shared by the source tree
    and a colcon install of the same sources, which then load instead of compiling again)."""
    import numba
    return os.environ.get("AUTOTIGHT_KERNEL_CACHE") or os.path.join(
        sys.prefix, "var", "cache", "autotight_ros", f"numba-{numba.__version__}")


def _install_cache_locator() -> None:
    """Cache the kernels of this package by *content*, not by file location: numba's own
    locators key the cache directory on the source path, so an installed copy (colcon) would
    compile everything again (minutes on a loaded 2-core machine). numba already stamps a cache
    entry with the SHA-256 of the source file; this locator only fixes the directory. Falls back to
    numba's defaults when that directory is not writable."""
    from numba.core import caching

    here = os.path.dirname(os.path.abspath(__file__))

    class _KernelCacheLocator(caching.InTreeCacheLocator):
        def __init__(self, py_func, py_file):
            super().__init__(py_func, py_file)
            self._cache_path = kernel_cache_dir()

        @classmethod
        def from_function(cls, py_func, py_file):
            parts = os.path.normpath(os.path.abspath(py_file)).split(os.sep)
            if parts[-3:-1] != ["autotight_ros", "kernels"] and os.path.dirname(py_file) != here:
                return None
            return super().from_function(py_func, py_file)

    locators = caching.CacheImpl._locator_classes
    if not any(getattr(c, "__name__", "") == "_KernelCacheLocator" for c in locators):
        locators.insert(0, _KernelCacheLocator)


def njit(fn):
    """``numba.njit(cache=True)`` of ``fn`` under the numba backend; ``fn`` itself otherwise."""
    if not COMPILED:
        return fn
    import numba
    return numba.njit(cache=True, nogil=True)(fn)


if COMPILED:
    _install_cache_locator()
