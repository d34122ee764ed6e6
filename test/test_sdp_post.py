"""The one compiled SDP call (kernels/sdp_post.py: conditioning, IPM, assembly) against the numpy
oracle (test/ipm_oracle.py and numpy's assembly) on random problems, and a planted wrong dual
on the SDP route refused by the judge.

The random problems are built so that the answer is checkable without the code under test: a
known feasible lift x0 (every constraint has x0^T A_i x0 = 0), a positive definite cost (the SDP
is bounded), one coordinate no constraint touches (the elimination of the free coordinates runs)
and one constraint that is a multiple of another (the conditioning drops it: its multiplier must
come back as 0)."""

import numpy as np
import pytest
from ipm_oracle import ipm_reference

from autotight_ros.estimators import EstimatorConfig, WahbaEstimator
from autotight_ros.problems.wahba import simulate_stereo
from autotight_ros.sdp import FastSdpSolver, SdpSettings
from autotight_ros.sdp.fast import FastSdpSolver as _Fast
from autotight_ros.sdp.result import svr

IPM = SdpSettings(solver="ipm")


def _random_problem(seed: int):
    """(A0, As, Q, x0) with n in 5..8, homogenising coordinate 0, last coordinate free."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(5, 9))
    x0 = np.concatenate([[1.0], rng.standard_normal(n - 1)])
    A0 = np.zeros((n, n))
    A0[0, 0] = 1.0
    xs = x0[:-1]  # the constraints act on the first n - 1 coordinates only
    As = []
    for _ in range(int(rng.integers(2, 2 * n))):
        R = rng.standard_normal((n - 1, n - 1))
        R = 0.5 * (R + R.T) * (rng.random((n - 1, n - 1)) < 0.5)
        R = 0.5 * (R + R.T)
        R -= (xs @ R @ xs) / (xs @ xs) ** 2 * np.outer(xs, xs)  # x0^T A x0 = 0
        A = np.zeros((n, n))
        A[:-1, :-1] = R
        As.append(A)
    As.append(-2.5 * As[0])  # dependent: dropped by the conditioning
    G = rng.standard_normal((n, n))
    Q = G @ G.T + 0.1 * np.eye(n)
    return A0, As, Q, x0


def test_compiled_sdp_call_matches_the_numpy_oracle_on_random_problems():
    """Ten random problems; the IPM solves most of them (a stalled one goes to Clarabel, as the
    route does, and is not compared)."""
    solved = sum(_check_against_oracle(seed) for seed in range(10))
    assert solved >= 8


def _check_against_oracle(seed: int) -> bool:
    A0, As, Q, x0 = _random_problem(seed)
    for A in As:
        assert abs(x0 @ A @ x0) <= 1e-9 * (1 + np.abs(A).max() * (x0 @ x0))
    solver = FastSdpSolver(A0, As, IPM, h_index=0)
    res = solver.solve(Q)
    assert res.status == "optimal"
    if res.info["solver"] != "ipm":
        assert res.info["ipm_status"].startswith("ipm_")
        return False
    cs = solver.constraints
    assert len(cs.kept) < len(As)  # the dependent constraint is not among the kept ones
    # oracle: the numpy transcription of the IPM on the full (not eliminated) conditioned problem
    q = np.linalg.norm(Q)
    st = IPM
    m = len(cs.mats)
    b = np.zeros(m)
    b[0] = 1.0
    flat = cs.mats.reshape(m, -1)
    Lg = np.linalg.cholesky(flat @ flat.T)
    X2, y2, _, code, _ = ipm_reference(
        Q / q, cs.mats, b, Lg, 1.0, 0.5, st.tol_gap_abs, st.tol_gap_rel, st.tol_feas, st.max_iter
    )
    assert code == 0
    # the primal optimum (unique for a positive definite random cost) and the optimal value
    assert abs(np.sum(Q * res.X) - np.sum(Q * X2)) <= 1e-7 * q
    # the oracle's y_0 is -rho of the conditioned problem: dual cost -rho = y_0 q / norm_0
    assert abs(res.dual_cost - y2[0] * q / cs.norms[0]) <= 1e-7 * q
    np.testing.assert_allclose(res.X, X2, atol=1e-4)
    assert abs(res.X[0, 0] - 1.0) <= 1e-7
    for A in As:  # primal feasibility of the dropped constraint too
        assert abs(np.sum(A * res.X)) <= 1e-6 * (1 + np.abs(A).max())
    # the assembly, recomputed with numpy from the call's own primal and multipliers
    H = Q + res.rho * A0 + sum(lam * A for lam, A in zip(res.lam, As))
    np.testing.assert_allclose(res.H, H, atol=1e-12 * q * (1 + np.abs(res.lam).sum()))
    assert res.lam[len(As) - 1] == 0.0 and res.lam.shape == (len(As),)
    assert res.cost == pytest.approx(float(np.sum(Q * res.X)), rel=1e-12, abs=1e-14 * q)
    ratio = svr(res.X)
    assert res.svr == pytest.approx(ratio, rel=1e-6) or (np.isinf(ratio) and np.isinf(res.svr))
    np.testing.assert_allclose(res.x, res.X[:, 0] / np.sqrt(res.X[0, 0]), rtol=1e-12)
    # the dual is feasible: H is PSD to the solver's tolerance
    assert np.linalg.eigvalsh(res.H / q)[0] >= -1e-6
    return True


def test_planted_wrong_dual_is_refused(monkeypatch):
    """The SDP route publishes no bound from the solver's word: multipliers that claim more than
    the optimum (rho lowered, lam scrambled) give an uncertified pose, and whatever is published
    never bounds above the feasible cost."""
    rng = np.random.default_rng(5)
    _, meas = simulate_stereo(rng, noise=1.0, n_landmarks=12)
    honest = WahbaEstimator(EstimatorConfig(strategy="sdp")).estimate(meas)
    assert honest.certified
    solve = _Fast.solve

    def lying(self, Q, time_limit_s=None):
        res = solve(self, Q, time_limit_s)
        q = float(np.linalg.norm(Q))
        res.rho -= 0.3 * q  # claims a lower bound 0.3 |Q| above the true one
        res.dual_cost = -res.rho
        res.lam = res.lam + 0.5 * q * rng.standard_normal(res.lam.shape)
        return res

    monkeypatch.setattr(_Fast, "solve", lying)
    est = WahbaEstimator(EstimatorConfig(strategy="sdp")).estimate(meas)
    # a certificate may only come from valid multipliers (the repair may find some): then its
    # bound is below the feasible cost and the pose is the honest one
    if est.certified:
        assert est.dual_cost <= est.cost * (1 + 1e-9) + 1e-12
        assert est.cost == pytest.approx(honest.cost, rel=1e-6)
    else:
        assert est.status in ("not_certified", "solver_error")
    assert not (est.dual_cost > honest.cost * (1 + 1e-6) + 1e-12)


def test_template_data_is_built_once_per_problem(monkeypatch):
    """The conditioned constraint set, the IPM's non-zeros and Gram factor and the compiled
    call's arguments depend only on the template: built once per estimator, not per pose."""
    from autotight_ros.sdp import conditioning, ipm

    calls = {"build": 0, "ipm": 0}
    build, ipm_init = conditioning.ConstraintSet.build.__func__, ipm.IpmSdp.__init__

    def counted_build(cls, *args, **kwargs):
        calls["build"] += 1
        return build(cls, *args, **kwargs)

    def counted_ipm(self, *args, **kwargs):
        calls["ipm"] += 1
        ipm_init(self, *args, **kwargs)

    monkeypatch.setattr(conditioning.ConstraintSet, "build", classmethod(counted_build))
    monkeypatch.setattr(ipm.IpmSdp, "__init__", counted_ipm)
    est = WahbaEstimator(EstimatorConfig(strategy="sdp"))
    rng = np.random.default_rng(9)
    for _ in range(4):
        assert est.estimate(simulate_stereo(rng, noise=1.0, n_landmarks=10)[1]).ok
    assert calls == {"build": 1, "ipm": 1}
