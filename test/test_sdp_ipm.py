"""The dense interior-point SDP solver (sdp/ipm.py, kernels/sdp_ipm.py) against Clarabel, the
numpy oracle test/ipm_oracle.py, bad inputs and the Clarabel fallback.

Clarabel (an independent solver) is the oracle of the optimum: objective, dual cost and the
certificate matrix H must agree to the solvers' tolerance on tight and non-tight Wahba and
range-only relaxations."""

import numpy as np
import pytest
import scipy.sparse as sp
from ipm_oracle import ipm_reference_eliminated

from autotight_ros.estimators.wahba import _Conditioned
from autotight_ros.kernels.sdp_ipm import MAX_ITER, START_S, START_X, ipm_solve, ipm_solve_from
from autotight_ros.problems.range_only import RangeOnlyLifter, condition_ranges
from autotight_ros.problems.wahba import WahbaLifter, simulate_stereo
from autotight_ros.sdp import FastSdpSolver, SdpSettings
from autotight_ros.sdp.conditioning import ConstraintSet
from autotight_ros.sdp.ipm import IpmSdp

WAHBA = WahbaLifter()
WAHBA_TIGHT = WAHBA.get_A_primary() + WAHBA.analytic_redundant_constraints()
IPM, CLARABEL = SdpSettings(solver="ipm"), SdpSettings(solver="clarabel")


def _wahba(seed, n_landmarks=12, noise=1.0):
    _, meas = simulate_stereo(np.random.default_rng(seed), noise=noise, n_landmarks=n_landmarks)
    return WAHBA.get_Q(_Conditioned(meas).meas)


def _range(seed, lifting="z", noise=0.1):
    lifter = RangeOnlyLifter(lifting=lifting)
    _, meas = lifter.simulate(np.random.default_rng(seed), noise=noise, n_anchors=8)
    return lifter, lifter.get_Q(condition_ranges(meas[0])[0])


def _agree(A0, As, Q, rank_one: bool):
    ipm, ref = (FastSdpSolver(A0, As, s).solve(Q) for s in (IPM, CLARABEL))
    assert ipm.ok and ref.ok, (ipm.status, ipm.info, ref.status)
    assert ipm.info["solver"] == "ipm" and ref.info["solver"] == "clarabel"
    scale = np.linalg.norm(Q)
    # both stop at a duality gap of 1e-9 on the conditioned problem (||Q||_F = 1)
    assert abs(ipm.cost - ref.cost) <= 1e-8 * scale + 1e-6 * abs(ref.cost)
    assert abs(ipm.dual_cost - ref.dual_cost) <= 1e-8 * scale + 1e-6 * abs(ref.dual_cost)
    assert abs(ipm.cost - ipm.dual_cost) <= 1e-8 * scale + 1e-6 * abs(ipm.cost)
    for res in (ipm, ref):  # PSD to the solvers' feasibility tolerance
        assert np.linalg.eigvalsh(res.H / scale)[0] > -1e-6
    if rank_one:
        assert ipm.svr > 1e6 and ref.svr > 1e6
        assert np.allclose(ipm.x, ref.x, atol=1e-3)
        # the optimal duals form a face when redundant constraints are present (H is not unique),
        # but every optimal H is PSD and annihilates the rank-one solution, as Clarabel's does
        for res in (ipm, ref):
            assert np.linalg.norm(res.H @ ipm.x) <= 1e-4 * scale
    else:
        assert ipm.svr < 1e6 and ref.svr < 1e6
    return ipm, ref


@pytest.mark.parametrize("seed", range(4))
def test_ipm_matches_clarabel_on_tight_wahba(seed):
    _agree(WAHBA.get_A0(), WAHBA_TIGHT, _wahba(seed, n_landmarks=6 + 5 * seed), rank_one=True)


def test_ipm_matches_clarabel_on_non_tight_relaxations():
    """Primary constraints only, noisy: not rank one for these seeds (checked by Clarabel)."""
    non_tight = 0
    for seed in range(6):
        Q = _wahba(100 + seed, n_landmarks=4, noise=20.0)
        ref = FastSdpSolver(WAHBA.get_A0(), WAHBA.get_A_primary(), CLARABEL).solve(Q)
        _agree(WAHBA.get_A0(), WAHBA.get_A_primary(), Q, rank_one=ref.svr > 1e6)
        non_tight += ref.svr < 1e6
    # the y lifting of range-only is not rank-tight (docs/core-sdp.md: SVR ~ 2.5)
    lifter, Q = _range(3, lifting="y")
    _agree(lifter.get_A0(), lifter.get_A_primary(), Q, rank_one=False)
    assert non_tight >= 1


@pytest.mark.parametrize("seed", range(3))
def test_ipm_matches_clarabel_on_range_only_z(seed):
    lifter, Q = _range(seed)
    _agree(lifter.get_A0(), lifter.get_A_primary(), Q, rank_one=True)


def test_translation_is_eliminated_for_wahba_and_not_for_range():
    ipm = IpmSdp(ConstraintSet.build(WAHBA.get_A0(), WAHBA_TIGHT), IPM)
    assert len(ipm.f) == 3 and len(ipm.s) == 10
    lifter = RangeOnlyLifter(lifting="z")
    assert IpmSdp(ConstraintSet.build(lifter.get_A0(), lifter.get_A_primary()), IPM).block is None


def test_compiled_kernel_and_numpy_oracle_take_the_same_iterations():
    cs = ConstraintSet.build(WAHBA.get_A0(), WAHBA_TIGHT)
    ipm = IpmSdp(cs, IPM)
    for seed in range(5):
        Q = _wahba(seed + 20)
        Qn = Q / np.linalg.norm(Q)
        X, y, status, it = ipm.solve(Qn)
        d, st = ipm.block, IPM
        X2, y2, code2, it2 = ipm_reference_eliminated(
            Qn,
            ipm.s,
            ipm.f,
            d.mats,
            ipm.b,
            d.Lg,
            1.0,
            0.5,
            st.tol_gap_abs,
            st.tol_gap_rel,
            st.tol_feas,
            st.max_iter,
        )
        assert status == "optimal" and code2 == 0
        assert abs(it - it2) <= 1
        # same objectives to the gap tolerance; X to the accuracy an SDP solution has at a gap of
        # 1e-9 (x ~ sqrt of it); y only through the dual objective (the optimal duals are a face)
        assert abs(np.sum(Qn * X) - np.sum(Qn * X2)) <= 2e-9
        assert abs(y[0] - y2[0]) <= 2e-9 * (1 + abs(y[0]))
        assert np.allclose(X, X2, atol=1e-4)


def test_ipm_from_a_start_is_the_cold_solve_there_and_solves_from_a_warm_one():
    """``ipm_solve_from`` at the cold start is ``ipm_solve`` bitwise; from a warm start built
    from the solution (blended towards the centre) it reaches the same optimal value in fewer
    iterations, and from a start far off (a wrong rank-one point) it still solves."""
    ipm = IpmSdp(ConstraintSet.build(WAHBA.get_A0(), WAHBA_TIGHT), IPM)
    d, st = ipm.full, IPM
    tols = (st.tol_gap_abs, st.tol_gap_rel, st.tol_feas, st.max_iter)
    n, m = ipm.n, ipm.m
    for seed in range(3):
        Q = _wahba(seed + 40)
        Qn = np.ascontiguousarray(Q / np.linalg.norm(Q))
        data = (Qn, d.ptr, d.ri, d.ci, d.vv, ipm.b, d.Lg)
        X, y, S, code, it = ipm_solve(*data, START_X, START_S, *tols)
        cold = (START_X * np.eye(n), np.zeros(m), START_S * np.eye(n))
        X1, y1, S1, code1, it1 = ipm_solve_from(*data, *cold, *tols)
        assert code == code1 == 0 and it == it1
        assert np.array_equal(X, X1) and np.array_equal(y, y1) and np.array_equal(S, S1)
        _, V = np.linalg.eigh(X)
        x = V[:, -1] / np.sqrt(np.sum(d.mats[0] * np.outer(V[:, -1], V[:, -1])))
        warm = (0.8 * np.outer(x, x) + 0.2 * np.eye(n), 0.8 * y, 0.8 * S + 0.1 * np.eye(n))
        X2, y2, _, code2, it2 = ipm_solve_from(*data, *warm, *tols)
        assert code2 == 0 and it2 < it
        assert abs(np.sum(Qn * X2) - np.sum(Qn * X)) <= 1e-8
        z = np.random.default_rng(seed).standard_normal(n)
        z /= np.sqrt(np.sum(d.mats[0] * np.outer(z, z)))
        far = (0.9 * np.outer(z, z) + 0.1 * np.eye(n), np.zeros(m), START_S * np.eye(n))
        X3, _, _, code3, _ = ipm_solve_from(*data, *far, *tols)
        assert code3 == 0 and abs(np.sum(Qn * X3) - np.sum(Qn * X)) <= 1e-8


def _bad_problems():
    n = 4
    A0 = np.zeros((n, n))
    A0[-1, -1] = 1.0
    # <I, X> = 0 with X >= 0 forces X = 0, contradicting X[h, h] = 1: primal infeasible
    yield "infeasible", A0, [np.eye(n) - A0 * 0.0], np.diag([1.0, 2.0, 3.0, 0.0])
    # min <-I, X> with only X[h, h] = 1: unbounded below
    yield "unbounded", A0, [], -np.eye(n)
    # constraints that pin nothing but the homogenisation, cost with a NaN
    Qnan = np.eye(n)
    Qnan[0, 1] = Qnan[1, 0] = np.nan
    yield "nan", A0, [], Qnan


@pytest.mark.parametrize("case", ["infeasible", "unbounded", "nan"])
def test_bad_problems_give_a_failure_status_not_a_crash(case):
    name, A0, As, Q = next(p for p in _bad_problems() if p[0] == case)
    ipm = IpmSdp(ConstraintSet.build(A0, As), IPM)
    X, y, status, it = ipm.solve(Q)
    assert status != "optimal" and status.startswith("ipm_")
    if case != "nan":
        # the fast solver then asks Clarabel, which reports the problem; nothing raises
        res = FastSdpSolver(A0, As, IPM).solve(Q)
        assert not res.ok and res.info.get("ipm_status", "").startswith("ipm_")


def test_a_failing_ipm_falls_back_to_clarabel_visibly(monkeypatch):
    """Both IPM routes of FastSdpSolver.solve (the fused kernel for a dense float Q, IpmSdp for
    any other Q) report an IPM failure and let Clarabel solve the pose."""
    from autotight_ros.kernels import sdp_post

    Q = _wahba(7)
    solver = FastSdpSolver(WAHBA.get_A0(), WAHBA_TIGHT, IPM)
    fused = sdp_post.solve_and_assemble

    def max_iter(Qc, *args):
        out = list(fused(Qc, *args))
        out[0] = MAX_ITER
        return tuple(out)

    monkeypatch.setattr(sdp_post, "solve_and_assemble", max_iter)
    monkeypatch.setattr(IpmSdp, "solve", lambda self, Qn: (None, None, "ipm_max_iter", 100))
    for cost in (Q, sp.csr_matrix(Q)):
        res = solver.solve(cost)
        assert res.ok and res.info["solver"] == "clarabel"
        assert res.info["ipm_status"] == "ipm_max_iter"
    assert solver.ipm_fallbacks == 2

    def boom(*args):
        raise ArithmeticError("kernel trouble")

    monkeypatch.setattr(sdp_post, "solve_and_assemble", boom)
    monkeypatch.setattr(IpmSdp, "solve", boom)
    for cost in (Q, sp.csr_matrix(Q)):
        res = solver.solve(cost)
        assert res.ok and "kernel trouble" in res.info["ipm_status"]
    assert solver.ipm_fallbacks == 4


@pytest.mark.parametrize("seed", [3, 11])
def test_fused_route_agrees_with_the_python_route(seed):
    """kernels.sdp_post (one compiled call) against IpmSdp + numpy assembly (a sparse Q takes
    that route): same status and iterations, same primal, multipliers, H, cost and extraction."""
    Q = _wahba(seed)
    solver = FastSdpSolver(WAHBA.get_A0(), WAHBA_TIGHT, IPM)
    a, b = solver.solve(Q), solver.solve(sp.csr_matrix(Q))
    assert a.info["solver"] == b.info["solver"] == "ipm" and a.status == b.status == "optimal"
    assert a.iterations == b.iterations
    scale = np.linalg.norm(Q)
    np.testing.assert_allclose(a.X, b.X, atol=1e-9)
    np.testing.assert_allclose(a.H / scale, b.H / scale, atol=1e-8)
    np.testing.assert_allclose(a.x, b.x, atol=1e-8)
    assert abs(a.cost - b.cost) <= 1e-9 * scale and abs(a.rho - b.rho) <= 1e-9 * scale
    assert a.lam.shape == b.lam.shape and np.all((a.lam == 0) == (b.lam == 0))
    assert a.svr > 1e6 and b.svr > 1e6
    with pytest.raises(ValueError, match="non-finite"):
        solver.solve(np.full_like(Q, np.nan))


def test_solver_setting_is_checked():
    assert SdpSettings().solver == "ipm"
    with pytest.raises(ValueError, match="solver"):
        SdpSettings(solver="mosek")


def test_node_warm_up_loads_the_ipm_kernels():
    """estimators.warmup (node start, make kernels) loads both IPM entry points, so a node's first
    SDP fallback does not compile them."""
    from autotight_ros.kernels import sdp_ipm

    sdp_ipm.warm_up()
    assert sdp_ipm.ipm_solve.signatures and sdp_ipm.ipm_solve_eliminated.signatures
    from autotight_ros.kernels import sdp_post

    assert sdp_post.solve_and_assemble.signatures
