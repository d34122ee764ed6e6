"""Sufficient subset (learning/reduce.py, paper 000 V-D) on a small robust case: TLS range-only with
four anchors and one outlier (cost-tight with the shipped templates). The subset it returns and
the eq-25 optimum are checked with CVXPY (a modelled primal SDP / L1 problem written here, sharing
no code with the package's Clarabel assembly)."""

import cvxpy as cp
import numpy as np
import pytest
import scipy.sparse as sp

from autotight_ros.constraints.templates import load_templates
from autotight_ros.learning.reduce import l1_order, reduce_constraints, svec_sparse
from autotight_ros.learning.tightness import LEARNING_SDP_SETTINGS, make_setup
from autotight_ros.linalg.svec import svec
from autotight_ros.paths import templates_dir
from autotight_ros.problems.range_tls import RangeTLSLifter, tls_local_solve

RDG_MAX = 1e-3  # paper 000 VI-A


@pytest.fixture(scope="module")
def case():
    lifter = RangeTLSLifter(n_anchors=4, box=1.0)
    mats = load_templates(templates_dir() / "range-tls.json").apply(lifter, subset="all")
    rng = np.random.default_rng(6000)  # tools/range_tls_study.py's seed of N = 4, 20 %
    setup = make_setup(
        lifter,
        lambda r: lifter.simulate(r, noise=1e-2, outlier_fraction=0.2),
        lambda m, init: tls_local_solve(lifter, m, init),
        rng,
        settings=LEARNING_SDP_SETTINGS,
    )
    return setup, mats


def _primal_value(setup, mats) -> float:
    """min <Q, X> s.t. X_hh = 1, <A_i, X> = 0, X >= 0, modelled in CVXPY (Q scaled to unit norm
    and the value scaled back)."""
    n, h = setup.lifter.dim, setup.lifter.h_index
    scale = np.linalg.norm(setup.Q)
    X = cp.Variable((n, n), PSD=True)
    cons = [X[h, h] == 1] + [cp.trace(sp.csr_matrix(A).toarray() @ X) == 0 for A in mats]
    prob = cp.Problem(cp.Minimize(cp.trace((setup.Q / scale) @ X)), cons)
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    if prob.status in (cp.UNBOUNDED, cp.UNBOUNDED_INACCURATE):
        return -np.inf  # e.g. A0 alone: Q is indefinite
    assert prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
    return float(prob.value) * scale


def _rdg(setup, mats) -> float:
    return (setup.cost_local - _primal_value(setup, mats)) / setup.cost_local


def test_svec_sparse_is_svec():
    rng = np.random.default_rng(1)
    M = sp.random(7, 7, density=0.4, random_state=2) + sp.identity(7)
    M = M + M.T
    assert np.allclose(svec_sparse(M).toarray().ravel(), svec(M.toarray()))
    dense = rng.normal(size=(5, 5))
    assert np.allclose(svec_sparse(sp.csr_matrix(dense)).toarray().ravel(), svec(dense))


def test_l1_order_reaches_the_eq25_optimum(case):
    """The directly assembled eq 25 returns a feasible certificate whose |lambda|_1 is within the
    loose gap of the optimum of the same problem modelled in CVXPY at a tight gap."""
    setup, mats = case
    l1 = l1_order(setup, mats)
    form = l1.status.split("(")[-1].rstrip(")")
    assert l1.status.split(" ")[0] in ("Solved", "AlmostSolved"), l1.status
    lifter = setup.lifter
    Qn = setup.Q / np.linalg.norm(setup.Q)
    unit = [sp.csr_matrix(A).toarray() / sp.linalg.norm(A) for A in mats]
    x = setup.x_hat / setup.x_hat[lifter.h_index]
    A0 = sp.csr_matrix(lifter.get_A0()).toarray()
    y = cp.Variable(len(mats) + 1)
    H = Qn + y[0] * A0 + sum(y[i + 1] * unit[i] for i in range(len(mats)))
    cons = [(H + H.T) / 2 >> 0]
    if form == "exact":
        cons.append(H @ x == 0)
    elif form == "relaxed":
        cons.append(cp.abs(H @ x) <= 1e-6)
    else:
        q_hat = float(x @ Qn @ x)
        cons.append(-y[0] >= q_hat * (1 - 1e-3))
    prob = cp.Problem(cp.Minimize(cp.norm1(y[1:])), cons)
    prob.solve(solver=cp.CLARABEL, tol_gap_rel=1e-8, tol_gap_abs=1e-10, tol_feas=1e-10)
    assert prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
    ours = float(np.sum(np.abs(l1.lam)))
    assert 0.95 * prob.value <= ours <= 1.3 * prob.value + 1e-9
    assert len(set(l1.order.tolist())) == len(mats)


def test_sufficient_subset_is_cost_tight_by_an_independent_sdp(case):
    """Exact bisection and the coarse one (resolution 8) both return a prefix that a CVXPY primal
    SDP finds cost-tight; the coarse k is at most 8 above the exact one; the full set is tight and
    A0 alone is not (unbounded: the reduction has something to reduce)."""
    setup, mats = case
    exact = reduce_constraints(setup, mats)
    coarse = reduce_constraints(setup, mats, resolution=8)
    assert exact.k_cost is not None and coarse.k_cost is not None
    assert 0 < exact.k_cost < len(mats)
    assert exact.k_cost <= coarse.k_cost <= exact.k_cost + 8
    assert exact.timings["l1_s"] > 0 and len(exact.timings["sdp_s"]) >= 3
    assert _rdg(setup, mats) <= RDG_MAX
    assert _rdg(setup, []) > 10 * RDG_MAX
    for red in (exact, coarse):
        assert _rdg(setup, [mats[i] for i in red.sufficient("cost")]) <= RDG_MAX
    # x_hat^T H x_hat = q_hat - d for the feasible x_hat: a dual cost above q_hat needs H < 0
    full = exact.evaluations[len(mats)]
    assert np.isfinite(full.h_min_eig)
    assert full.rdg >= 0 or full.h_min_eig < 0
