"""Our estimators behind the same ``solve(instance)`` interface as the peers.

Each solve returns the full ``Estimate`` (pose / position plus certificate) so the report can
state which fraction of the timed poses was certified.
"""
from __future__ import annotations

import importlib
from typing import Callable

from autotight_ros.types import Estimate

from .instances import RangeInstance, StereoInstance

STRATEGIES = {"ours_local_certify": "local_certify", "ours_sdp": "sdp"}


def _import(module: str, name: str):
    """``autotight_ros.estimators.<module>.<name>``. Our own estimator is never "missing": an
    ImportError or a missing name propagates, so the suite reports itself broken."""
    return getattr(importlib.import_module(f"autotight_ros.estimators.{module}"), name)


def _checked(est: Estimate) -> Estimate:
    if not est.ok:
        raise RuntimeError(f"estimate {est.status}: {est.reason}")
    return est


def make_ours_wahba(strategy: str) -> Callable[[StereoInstance], Estimate]:
    """``WahbaEstimator`` with the default ``EstimatorConfig`` and the given strategy."""
    config = _import("config", "EstimatorConfig")(strategy=strategy)
    estimator = _import("wahba", "WahbaEstimator")(config)
    return lambda inst: _checked(estimator.estimate(inst.meas))


def make_ours_range(strategy: str) -> Callable[[RangeInstance], Estimate]:
    """``RangeOnlyEstimator`` with the default ``EstimatorConfig`` and the given strategy."""
    config = _import("config", "EstimatorConfig")(strategy=strategy)
    estimator = _import("range", "RangeOnlyEstimator")(config)
    return lambda inst: _checked(estimator.estimate(inst.meas))


def wahba_solvers() -> dict[str, Callable]:
    return {name: (lambda s=s: make_ours_wahba(s)) for name, s in STRATEGIES.items()}


def range_solvers() -> dict[str, Callable]:
    return {name: (lambda s=s: make_ours_range(s)) for name, s in STRATEGIES.items()}
