"""Which constraint matrices (besides A0) enter the relaxation: primary +/- redundant.

``ConstraintProvider.constraints(lifter, parameters)`` returns the full list (primary first) of
``<A_i, X> = 0`` matrices. Providers that do not depend on the parameters (landmarks) let the
estimators build the SDP and the certificate once and reuse them for every pose.
The learning layer registers its ``TemplateConstraints`` factory under ``"templates"`` with
:func:`register_provider` (issue 3); until then that choice raises a clear error.
"""
from __future__ import annotations

from typing import Callable, Optional

import scipy.sparse as sp


class ConstraintProvider:
    """Base class; subclasses override :meth:`redundant`."""

    name = "provider"
    depends_on_parameters = False

    def constraints(self, lifter, parameters: Optional[dict] = None) -> list[sp.csr_matrix]:
        return list(lifter.get_A_primary()) + list(self.redundant(lifter, parameters))

    def redundant(self, lifter, parameters: Optional[dict] = None) -> list[sp.csr_matrix]:
        return []


class PrimaryOnly(ConstraintProvider):
    """No redundant constraints (the plain relaxation of paper 000 eq 7)."""

    name = "primary"


class AnalyticWahbaConstraints(ConstraintProvider):
    """Paper 001 eq 25 (C C^T = I, the two other handedness sets, |c_j| = |r_k|), dependent
    matrices removed (``WahbaLifter.analytic_redundant_constraints(independent=True)``)."""

    name = "analytic"

    def redundant(self, lifter, parameters=None):
        if not hasattr(lifter, "analytic_redundant_constraints"):
            raise ValueError(f"lifter {lifter.name!r} has no analytic redundant constraints")
        return lifter.analytic_redundant_constraints(independent=True)


_FACTORIES: dict[str, Callable] = {}


def register_provider(name: str, factory: Callable) -> None:
    """Register ``factory(config, lifter) -> ConstraintProvider`` under a config name."""
    _FACTORIES[name] = factory


def make_provider(config, lifter) -> ConstraintProvider:
    """Provider for ``config.constraints`` ("primary", "analytic", or a registered name)."""
    name = config.constraints
    if name == "templates" and name not in _FACTORIES:
        try:  # the learning layer registers itself on import (it sits below the estimators)
            import autotight_ros.learning.provider  # noqa: F401
        except ImportError:
            pass
    if name in _FACTORIES:
        return _FACTORIES[name](config, lifter)
    if name == "primary":
        return PrimaryOnly()
    if name == "analytic":
        if hasattr(lifter, "analytic_redundant_constraints"):
            return AnalyticWahbaConstraints()
        return PrimaryOnly()  # range-only z: the substitution constraints are already tight
    raise ValueError(f"constraint set {name!r} is not available (no provider registered; the "
                     "learning layer registers 'templates')")
