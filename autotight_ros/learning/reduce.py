"""Sufficient subset of constraints (paper 000 V-D): L1 ordering (eq 25) plus bisection.

Eq 25: ``min ||lambda||_1  s.t.  H(rho, lambda) >= 0,  H(rho, lambda) x_hat = 0`` with
``H = Q + rho A0 + sum lambda_i A_i``, solved with CVXPY + Clarabel at a loose relative gap
(VI-A: 1e-1, the output only orders the constraints). Q and every A_i are scaled to unit
Frobenius norm first so the ordering does not depend on how a constraint happens to be scaled.
Constraints are then added in order of decreasing ``|lambda_i|`` and a bisection on their number
finds the smallest prefix that is cost-tight (and, separately, rank-tight).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from autotight_ros.learning.tightness import TightnessResult, ToySetup, check_tightness

#: Relative-gap termination of eq 25 (paper 000 VI-A).
L1_GAP_REL = 1e-1
#: Feasibility tolerance of eq 25; the equality H x_hat = 0 is relaxed to |.|_inf <= this when the
#: exact version is reported infeasible (x_hat comes from a local solver, so it is not exact).
L1_EQ_SLACK = 1e-6
#: Last resort of eq 25 when no certificate with H x_hat = 0 exists (a relaxation that is only
#: cost-tight to within the RDG threshold, e.g. rPPR at RDG 6e-4): drop H x_hat = 0 and ask for
#: a bound -rho within this relative gap of q_hat (the cost-tightness threshold, 0.1 %).
L1_BOUND_GAP = 1e-3


@dataclass
class L1Result:
    lam: np.ndarray  # multipliers of the unit-norm constraints
    order: np.ndarray  # constraint indices by decreasing |lam|
    status: str
    seconds: float


def l1_order(setup: ToySetup, constraints: Sequence[sp.spmatrix]) -> L1Result:
    """Solve eq 25 and order the constraints by decreasing |lambda_i|."""
    t0 = time.perf_counter()
    m = len(constraints)
    if m == 0:
        return L1Result(np.zeros(0), np.zeros(0, dtype=int), "empty", 0.0)
    lifter = setup.lifter
    n = lifter.dim
    Qn = setup.Q / max(np.linalg.norm(setup.Q), 1e-300)
    A0 = lifter.get_A0()
    mats = [A / sp.linalg.norm(A) for A in constraints]
    x = setup.x_hat / setup.x_hat[lifter.h_index]
    # vec(H) = vec(Qn) + V @ [rho, lam]  and  H x = Qn x + B @ [rho, lam]
    V = sp.hstack([_vec(M) for M in [A0] + mats]).tocsc()
    B = np.column_stack([np.asarray(M @ x).ravel() for M in [A0] + mats])
    y = cp.Variable(m + 1)
    S = cp.Variable((n, n), PSD=True)
    base = [cp.vec(S, order="F") == Qn.reshape(-1, order="F") + V @ y]
    objective = cp.Minimize(cp.norm1(y[1:]))
    status = "unsolved"
    method = setup.settings.direct_solve_method if setup.settings is not None else "qdldl"
    q_hat = float(x @ Qn @ x)
    for eq in ("exact", "relaxed", "bound"):
        if eq == "exact":
            lin = B @ y + Qn @ x == 0
        elif eq == "relaxed":
            lin = cp.abs(B @ y + Qn @ x) <= L1_EQ_SLACK
        else:
            lin = -y[0] >= q_hat - L1_BOUND_GAP * abs(q_hat)
        prob = cp.Problem(objective, base + [lin])
        try:
            with (
                warnings.catch_warnings()
            ):  # "inaccurate" is expected at this gap; only the order is used
                warnings.simplefilter("ignore", UserWarning)
                prob.solve(
                    solver=cp.CLARABEL,
                    tol_gap_rel=L1_GAP_REL,
                    tol_gap_abs=1e-6,
                    tol_feas=1e-7,
                    direct_solve_method=method,
                )
        except cp.error.SolverError as exc:
            status = f"exception: {exc}"
            continue
        status = f"{prob.status} ({eq})"
        if prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and y.value is not None:
            lam = np.asarray(y.value[1:], dtype=float)
            order = np.argsort(-np.abs(lam), kind="stable")
            return L1Result(lam, order, status, time.perf_counter() - t0)
    # eq 25 failed: keep the input order (documented fallback, reported in the status)
    return L1Result(
        np.zeros(m), np.arange(m), status + "; input order kept", time.perf_counter() - t0
    )


def _vec(M) -> sp.csc_matrix:
    """Column-major vec of a sparse matrix as an (n*n, 1) sparse column."""
    C = sp.coo_matrix(M)
    n = C.shape[0]
    return sp.csc_matrix((C.data, (C.col * n + C.row, np.zeros_like(C.row))), shape=(n * n, 1))


@dataclass
class Reduction:
    """Output of :func:`reduce_constraints`."""

    order: np.ndarray
    lam: np.ndarray
    l1_status: str
    k_cost: int | None  # smallest cost-tight prefix (None: not cost-tight with all)
    k_rank: int | None  # smallest rank-tight prefix (None: not rank-tight with all)
    evaluations: dict = field(default_factory=dict)  # k -> TightnessResult
    seconds: float = 0.0

    def sufficient(self, target: str = "rank") -> list[int] | None:
        """Constraint indices of the sufficient prefix for ``target`` ("rank" falls back to
        "cost" when rank-tightness is never reached)."""
        k = self.k_rank if target == "rank" else self.k_cost
        if k is None and target == "rank":
            k = self.k_cost
        return None if k is None else [int(i) for i in self.order[:k]]


def bisect_prefix(
    evaluate: Callable[[int], TightnessResult], m: int, is_tight: Callable[[TightnessResult], bool]
) -> int | None:
    """Smallest k in [0, m] with ``is_tight(evaluate(k))``, assuming monotonicity (V-D): try all,
    then none, then halve the interval until it has size one."""
    if not is_tight(evaluate(m)):
        return None
    if is_tight(evaluate(0)):
        return 0
    lo, hi = 0, m
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if is_tight(evaluate(mid)):
            hi = mid
        else:
            lo = mid
    return hi


def reduce_constraints(
    setup: ToySetup, constraints: Sequence[sp.spmatrix], thresholds=None
) -> Reduction:
    """Eq 25 ordering + bisection for the cost- and rank-tight prefixes."""
    t0 = time.perf_counter()
    l1 = l1_order(setup, constraints)
    cache: dict[int, TightnessResult] = {}

    def evaluate(k: int) -> TightnessResult:
        if k not in cache:
            cache[k] = check_tightness(setup, [constraints[i] for i in l1.order[:k]], thresholds)
        return cache[k]

    m = len(constraints)
    k_rank = bisect_prefix(evaluate, m, lambda r: r.is_tight("rank"))
    k_cost = bisect_prefix(evaluate, m if k_rank is None else k_rank, lambda r: r.is_tight("cost"))
    return Reduction(l1.order, l1.lam, l1.status, k_cost, k_rank, cache, time.perf_counter() - t0)


def tightness_study(
    setup: ToySetup,
    constraints: Sequence[sp.spmatrix],
    reduction: Reduction,
    max_points: int = 16,
    thresholds=None,
) -> list[TightnessResult]:
    """Tightness against the number of constraints added in eq-25 order (fig. 6/14); reuses the
    bisection's solves and adds an even grid of at most ``max_points`` prefixes."""
    m = len(constraints)
    ks = (
        set(range(m + 1))
        if m + 1 <= max_points
        else set(np.linspace(0, m, max_points).round().astype(int))
    )
    for k in (reduction.k_cost, reduction.k_rank):
        if k is not None:
            ks |= {max(k - 1, 0), k}
    out = []
    for k in sorted(ks):
        if k not in reduction.evaluations:
            reduction.evaluations[k] = check_tightness(
                setup, [constraints[i] for i in reduction.order[:k]], thresholds
            )
        out.append(reduction.evaluations[k])
    return out
