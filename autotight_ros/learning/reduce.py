"""Sufficient subset of constraints (paper 000 V-D): L1 ordering (eq 25) plus bisection.

Eq 25: ``min ||lambda||_1  s.t.  H(rho, lambda) >= 0,  H(rho, lambda) x_hat = 0`` with
``H = Q + rho A0 + sum lambda_i A_i``, solved with Clarabel (assembled directly, no modelling
layer) at a loose relative gap (VI-A: 1e-1, the output only orders the constraints). Q and
every A_i are scaled to unit Frobenius norm first so the ordering does not depend on how a
constraint happens to be scaled.
Constraints are then added in order of decreasing ``|lambda_i|`` and a bisection on their number
finds the smallest prefix that is cost-tight (and, separately, rank-tight).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import clarabel
import numpy as np
import scipy.sparse as sp

from autotight_ros.learning.tightness import TightnessResult, ToySetup, check_tightness
from autotight_ros.linalg.svec import SQRT2, svec
from autotight_ros.sdp import TightnessThresholds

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
    """Solve eq 25 and order the constraints by decreasing |lambda_i|.

    Assembled directly for Clarabel (no modelling layer): variables ``[rho, lam, t]``, cost
    ``sum t`` with ``|lam_i| <= t_i``, ``svec(H) in PSD`` and one of three linear forms tried in
    turn: ``H x_hat = 0`` (exact), ``|H x_hat|_inf <= L1_EQ_SLACK`` (relaxed), or the bound
    ``-rho >= q_hat (1 - L1_BOUND_GAP)`` (bound). The PSD block is built once and shared."""
    t0 = time.perf_counter()
    m = len(constraints)
    if m == 0:
        return L1Result(np.zeros(0), np.zeros(0, dtype=int), "empty", 0.0)
    lifter = setup.lifter
    n = lifter.dim
    Qn = setup.Q / max(np.linalg.norm(setup.Q), 1e-300)
    A0 = lifter.get_A0()
    mats = [A0] + [A / sp.linalg.norm(A) for A in constraints]
    x = setup.x_hat / setup.x_hat[lifter.h_index]
    # svec(H) = svec(Qn) + V y and H x = Qn x + B y, y = [rho, lam]
    V = sp.hstack([svec_sparse(M) for M in mats]).tocsc()
    B = sp.csc_matrix(np.column_stack([np.asarray(M @ x).ravel() for M in mats]))
    qx = Qn @ x
    q_hat = float(x @ qx)
    n_var, n_sv = 2 * m + 1, V.shape[0]
    eye_m = sp.identity(m, format="csc")
    zero_col = sp.csc_matrix((m, 1))
    # |lam_i| <= t_i:  lam - t <= 0 and -lam - t <= 0 (nonnegative cone, s = b - A z)
    A_abs = sp.vstack([sp.hstack([zero_col, eye_m, -eye_m]), sp.hstack([zero_col, -eye_m, -eye_m])])
    # svec(Qn) + V y in PSD:  s = svec(Qn) - (-V) y
    A_psd = sp.hstack([-V, sp.csc_matrix((n_sv, m))])
    B_full = sp.hstack([B, sp.csc_matrix((n, m))])
    cost = np.concatenate([np.zeros(m + 1), np.ones(m)])
    method = setup.settings.direct_solve_method if setup.settings is not None else "qdldl"
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_rel, st.tol_gap_abs, st.tol_feas = L1_GAP_REL, 1e-6, 1e-7
    st.direct_solve_method = method
    status = "unsolved"
    for eq in ("exact", "relaxed", "bound"):
        if eq == "exact":  # B y = -Qn x (zero cone)
            A_lin, b_lin, cone = B_full, -qx, clarabel.ZeroConeT(n)
        elif eq == "relaxed":  # |B y + Qn x| <= slack
            A_lin = sp.vstack([B_full, -B_full])
            b_lin = np.concatenate([L1_EQ_SLACK - qx, L1_EQ_SLACK + qx])
            cone = clarabel.NonnegativeConeT(2 * n)
        else:  # rho <= -q_hat (1 - gap)
            A_lin = sp.csc_matrix(([1.0], ([0], [0])), shape=(1, n_var))
            b_lin = np.array([-q_hat + L1_BOUND_GAP * abs(q_hat)])
            cone = clarabel.NonnegativeConeT(1)
        A = sp.vstack([A_lin, A_abs, A_psd]).tocsc()
        b = np.concatenate([b_lin, np.zeros(2 * m), svec(Qn)])
        cones = [cone, clarabel.NonnegativeConeT(2 * m), clarabel.PSDTriangleConeT(n)]
        P = sp.csc_matrix((n_var, n_var))
        sol = clarabel.DefaultSolver(P, cost, A, b, cones, st).solve()
        name = str(sol.status).split(".")[-1]
        status = f"{name} ({eq})"
        if name in ("Solved", "AlmostSolved"):
            lam = np.asarray(sol.x, dtype=float)[1 : m + 1]
            order = np.argsort(-np.abs(lam), kind="stable")
            return L1Result(lam, order, status, time.perf_counter() - t0)
    # eq 25 failed: keep the input order (documented fallback, reported in the status)
    return L1Result(
        np.zeros(m), np.arange(m), status + "; input order kept", time.perf_counter() - t0
    )


def svec_sparse(M: sp.spmatrix | np.ndarray) -> sp.csc_matrix:
    """svec of a sparse symmetric matrix (Clarabel's order, linalg/svec.py) as an (n(n+1)/2, 1)
    sparse column; the symmetric part is used."""
    C = sp.coo_matrix(M)
    n = C.shape[0]
    S = sp.coo_matrix(0.5 * (C + C.T))
    keep = S.row <= S.col
    r, c, v = S.row[keep], S.col[keep], S.data[keep]
    v = np.where(r == c, v, SQRT2 * v)
    idx = c * (c + 1) // 2 + r
    return sp.csc_matrix((v, (idx, np.zeros_like(idx))), shape=(n * (n + 1) // 2, 1))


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
    timings: dict = field(default_factory=dict)  # l1_s, sdp_s: {k: wall s of that SDP}

    def sufficient(self, target: str = "rank") -> list[int] | None:
        """Constraint indices of the sufficient prefix for ``target`` ("rank" falls back to
        "cost" when rank-tightness is never reached)."""
        k = self.k_rank if target == "rank" else self.k_cost
        if k is None and target == "rank":
            k = self.k_cost
        return None if k is None else [int(i) for i in self.order[:k]]


def bisect_prefix(
    evaluate: Callable[[int], TightnessResult],
    m: int,
    is_tight: Callable[[TightnessResult], bool],
    resolution: int = 1,
) -> int | None:
    """Smallest k in [0, m] with ``is_tight(evaluate(k))``, assuming monotonicity (V-D): try all,
    then none, then halve the interval until it has size ``resolution`` (1: the exact smallest k;
    larger: a k that is tight and within ``resolution`` of the smallest, fewer solves)."""
    if not is_tight(evaluate(m)):
        return None
    if is_tight(evaluate(0)):
        return 0
    lo, hi = 0, m
    while hi - lo > max(int(resolution), 1):
        mid = (lo + hi) // 2
        if is_tight(evaluate(mid)):
            hi = mid
        else:
            lo = mid
    return hi


def reduce_constraints(
    setup: ToySetup,
    constraints: Sequence[sp.spmatrix],
    thresholds: TightnessThresholds | None = None,
    resolution: int = 1,
    progress: Callable[[str], None] | None = None,
) -> Reduction:
    """Eq 25 ordering + bisection for the cost- and rank-tight prefixes (``resolution``: see
    :func:`bisect_prefix`). Wall time of eq 25 and of every SDP goes to ``Reduction.timings``."""
    t0 = time.perf_counter()
    say = progress or (lambda msg: None)
    l1 = l1_order(setup, constraints)
    say(f"eq 25: {l1.status}, {l1.seconds:.1f} s")
    cache: dict[int, TightnessResult] = {}
    timings: dict = {"l1_s": l1.seconds, "sdp_s": {}}

    def evaluate(k: int) -> TightnessResult:
        if k not in cache:
            t1 = time.perf_counter()
            cache[k] = check_tightness(setup, [constraints[i] for i in l1.order[:k]], thresholds)
            timings["sdp_s"][k] = time.perf_counter() - t1
            r = cache[k]
            say(
                f"k={k}: cost {r.cost_tight} rank {r.rank_tight} RDG {r.rdg:.3g} SVR {r.svr:.3g} "
                f"{r.status} {timings['sdp_s'][k]:.1f} s"
            )
        return cache[k]

    m = len(constraints)
    k_rank = bisect_prefix(evaluate, m, lambda r: r.is_tight("rank"), resolution)
    k_cost = bisect_prefix(
        evaluate, m if k_rank is None else k_rank, lambda r: r.is_tight("cost"), resolution
    )
    return Reduction(
        l1.order, l1.lam, l1.status, k_cost, k_rank, cache, time.perf_counter() - t0, timings
    )


def tightness_study(
    setup: ToySetup,
    constraints: Sequence[sp.spmatrix],
    reduction: Reduction,
    max_points: int = 16,
    thresholds: TightnessThresholds | None = None,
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
