"""The compiled per-pose kernels: numba ``njit(cache=True)``, the one implementation.

Every numeric formula of the per-pose path is written once, in this package, and compiled on
first use with ``cache=True`` (machine code kept on disk, so only the first process after an
install compiles; see docs/performance.md, "Compiled hot path"). numba is a hard, pinned
dependency (requirements.txt). ``AUTOTIGHT_BACKEND`` is read once, at import, for the old
switch: unset or ``numba`` is fine, anything else (the removed ``numpy`` mode included) is an
error, not a silent fallback.
"""

from __future__ import annotations

import hashlib
import os
import re
import sys

import numba

#: the only implementation of the kernels (the nodes log it at start-up)
BACKEND = "numba"


def _check_environment() -> None:
    wanted = os.environ.get("AUTOTIGHT_BACKEND", "").strip().lower()
    if wanted not in ("", BACKEND):
        raise ValueError(
            f"AUTOTIGHT_BACKEND={wanted!r}: the kernels have one implementation "
            f"({BACKEND!r}); unset the variable"
        )


_check_environment()


def kernel_cache_dir() -> str:
    """Where the compiled kernels are kept: ``AUTOTIGHT_KERNEL_CACHE``, else
    ``<sys.prefix>/var/cache/autotight_ros/numba-<version>`` (the venv: shared by the source tree
    and a colcon install of the same sources, which then load instead of compiling again)."""
    return os.environ.get("AUTOTIGHT_KERNEL_CACHE") or os.path.join(
        sys.prefix, "var", "cache", "autotight_ros", f"numba-{numba.__version__}"
    )


_KERNEL_IMPORT = re.compile(
    r"^[ \t]*from autotight_ros\.kernels(?:\.(\w+))? import[ \t]+(\([^)]*\)|[^\n]*)",
    re.MULTILINE,
)


def kernel_dependencies(py_file: str) -> dict[str, str]:
    """SHA-256 of every kernel module that ``py_file`` imports, directly or through another
    kernel module (by name: ``from autotight_ros.kernels[.m] import ...``). A compiled kernel
    holds the machine code of the kernels it calls, so its cache entry is stale when any of
    these change, not only when its own file does."""
    here = os.path.dirname(os.path.abspath(__file__))
    out: dict[str, str] = {}
    todo = [os.path.abspath(py_file)]
    while todo:
        path = todo.pop()
        try:
            with open(path, encoding="utf-8") as fh:
                text = fh.read()
        except OSError:
            continue
        for module, names in _KERNEL_IMPORT.findall(text):
            candidates = [module] if module else re.findall(r"\w+", names)
            for name in candidates:
                dep = os.path.join(here, f"{name}.py")
                if name in out or not os.path.isfile(dep):
                    continue
                with open(dep, "rb") as fh:
                    out[name] = hashlib.sha256(fh.read()).hexdigest()
                todo.append(dep)
    return out


def _install_cache_locator() -> None:
    """Cache the kernels of this package by *content*, not by file location: numba's own
    locators key the cache directory on the source path, so an installed copy (colcon) would
    compile everything again (minutes on a loaded 2-core machine). numba stamps a cache entry with
    the SHA-256 of the source file; this locator fixes the directory and adds the SHA-256 of every
    kernel module the file calls into (:func:`kernel_dependencies`). Falls back to numba's
    defaults when that directory is not writable."""
    from numba.core import caching

    here = os.path.dirname(os.path.abspath(__file__))

    class _KernelCacheLocator(caching.InTreeCacheLocator):
        def __init__(self, py_func, py_file):
            super().__init__(py_func, py_file)
            self._cache_path = kernel_cache_dir()

        def get_source_stamp(self):
            """numba's stamp of the file (SHA-256) plus those of the kernels it calls."""
            deps = tuple(sorted(kernel_dependencies(self._py_file).items()))
            return (super().get_source_stamp(), deps)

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
    """``numba.njit(cache=True, nogil=True)`` of ``fn``."""
    return numba.njit(cache=True, nogil=True)(fn)


_install_cache_locator()
