"""Compiled numeric kernels of the per-pose hot path (arrays in, arrays out; no decisions).

Decisions (certified or not, which candidate, thresholds) stay in the Python callers, so the
compiled and numpy paths share them; see :mod:`autotight_ros.kernels.backend`.
"""
from autotight_ros.kernels.backend import BACKEND, COMPILED  # noqa: F401
