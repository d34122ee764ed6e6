"""The per-pose hot path (docs/performance.md) against slow, independent oracles.

Every fast piece is checked against the straightforward computation it replaces: Q-only
Newton/GN against the residual-based solvers, the closed-form cost matrix against sum B^T W B,
the QR min-norm multipliers against numpy's lstsq, the eigenbasis barrier step against a direct
implementation, LAPACK wrappers against numpy, and the certificate's soundness against many
local starts. No timing assertions (timings are benchmarks).
"""

import math

import numpy as np
import pytest
from numpy_oracles import wahba_chart_jacobian

from autotight_ros.estimators import EstimatorConfig, WahbaEstimator
from autotight_ros.estimators.wahba import _Checked, _Conditioned, _WahbaAdapter
from autotight_ros.geometry.so3 import exp_so3, hat, project_so3, random_rotation
from autotight_ros.kernels.small import exp_so3 as exp_so3_kernel
from autotight_ros.linalg import lapack
from autotight_ros.linalg.finite_diff import central_hessian
from autotight_ros.local.q_solvers import gauss_newton_wahba_q, levenberg_marquardt_range_q
from autotight_ros.local.range_gn import gauss_newton_range
from autotight_ros.local.wahba_gn import gauss_newton_se3, scalar_weights, svd_closed_form
from autotight_ros.problems.range_only import RangeOnlyLifter
from autotight_ros.problems.wahba import (
    WahbaLifter,
    condition_wahba,
    simulate_stereo,
    wahba_B,
    wahba_cost_matrix,
)
from autotight_ros.sdp.conditioning import as_dense, q_scale_of
from autotight_ros.sdp.multiplier_search import Z_RADIUS, FamilySearch
from autotight_ros.sdp.settings import TightnessThresholds
from autotight_ros.types import Pose

LIFTER = WahbaLifter()


def _stereo(seed, n=20, noise=1.0):
    return simulate_stereo(np.random.default_rng(seed), noise=noise, n_landmarks=n)


def test_exp_so3_kernel_matches_rodrigues_reference():
    rng = np.random.default_rng(0)
    for scale in (1e-9, 1e-5, 0.3, 3.0):
        phi = rng.normal(size=3) * scale
        assert np.allclose(exp_so3_kernel(*phi.tolist()), exp_so3(phi), atol=1e-14)


def test_chart_jacobian_is_the_derivative_of_the_left_perturbation():
    rng = np.random.default_rng(1)
    C, t = random_rotation(rng), rng.normal(size=3)
    x = LIFTER.lift(Pose(C=C, t=t))
    L = wahba_chart_jacobian(x)
    assert np.allclose(L[:9, :3], np.vstack([-hat(C[:, j]) for j in range(3)]))
    eps = 1e-7
    for i in range(3):
        d = np.zeros(3)
        d[i] = eps
        dx = (LIFTER.lift(Pose(C=exp_so3(d) @ C, t=t)) - x) / eps
        assert np.allclose(dx, L[:, i], atol=1e-6)


def test_wahba_cost_matrix_equals_sum_of_BtWB():
    for seed, n in [(2, 5), (3, 60)]:
        _, meas = _stereo(seed, n)
        B = wahba_B(meas.landmarks, meas.points)
        ref = np.einsum("kai,kab,kbj->ij", B, meas.weights, B)
        Q = wahba_cost_matrix(meas.landmarks, meas.points, meas.weights)
        assert np.allclose(Q, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


def test_scalar_weights_without_inversion():
    rng = np.random.default_rng(4)
    A = rng.normal(size=(30, 3, 3))
    W = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(3)
    ref = 3.0 / np.trace(np.linalg.inv(W), axis1=1, axis2=2)
    assert np.allclose(scalar_weights(W), ref, rtol=1e-10)


@pytest.mark.parametrize("seed", range(4))
def test_q_newton_reaches_the_residual_gauss_newton_minimum(seed):
    _, meas = _stereo(seed + 10)
    cm, _ = condition_wahba(meas)
    Q = LIFTER.get_Q(cm)
    init = svd_closed_form(cm)
    ref = gauss_newton_se3(cm, init)
    C, t, f, _, converged = gauss_newton_wahba_q(Q, init.C, init.t)
    assert converged
    assert np.allclose(C, ref.pose.C, atol=1e-7) and np.allclose(t, ref.pose.t, atol=1e-7)
    assert abs(f - ref.cost) <= 1e-8 * ref.cost


def test_q_newton_hessian_matches_finite_differences():
    """The curvature term completing L^T Q L is the exact Hessian of x^T Q x on the chart."""
    gt, meas = _stereo(5)
    cm, cond = condition_wahba(meas)
    Q = LIFTER.get_Q(cm)
    pose = cond.to_conditioned(gt)
    C = exp_so3(np.array([0.05, -0.02, 0.03])) @ pose.C
    t = pose.t + 0.01

    def f(xi):
        x = LIFTER.lift(Pose(C=exp_so3(xi[:3]) @ C, t=t + xi[3:]))
        return x @ Q @ x

    H_fd = central_hessian(f, np.zeros(6), 1e-4)
    x = LIFTER.lift(Pose(C=C, t=t))
    L = wahba_chart_jacobian(x)
    r = Q @ x
    M = C @ r[:9].reshape(3, 3)
    H = L.T @ Q @ L
    H[:3, :3] += 0.5 * (M + M.T) - np.trace(M) * np.eye(3)
    assert np.allclose(2 * H, H_fd, rtol=1e-5, atol=1e-5 * np.abs(H_fd).max())


@pytest.mark.parametrize("seed", range(3))
def test_range_q_solver_matches_residual_lm(seed):
    lifter = RangeOnlyLifter(lifting="z")
    rng = np.random.default_rng(seed)
    theta, ms = lifter.simulate(rng, noise=0.05, n_anchors=8)
    meas = ms[0]
    Q = lifter.get_Q(meas)
    start = theta[0] + rng.normal(size=3) * 0.5
    ref = gauss_newton_range(meas, init=start)
    pos, cost, _, converged = levenberg_marquardt_range_q(Q, start)
    assert converged
    assert np.allclose(pos, ref.position, atol=1e-6)
    assert abs(cost - ref.cost) <= 1e-6 * max(ref.cost, 1e-12) + 1e-12


def test_lapack_wrappers_match_numpy():
    rng = np.random.default_rng(6)
    A = rng.normal(size=(7, 7))
    S = A @ A.T + np.eye(7)
    b = rng.normal(size=7)
    x, ok = lapack.spd_solve(S, b)
    assert ok and np.allclose(x, np.linalg.solve(S, b))
    assert not lapack.spd_solve(-S, b)[1]
    assert np.allclose(lapack.solve(A, b), np.linalg.solve(A, b))
    assert np.allclose(lapack.eigvalsh(S), np.linalg.eigvalsh(S))
    w, V = lapack.eigh(S)
    assert np.allclose((V * w) @ V.T, S)
    M = rng.normal(size=(3, 3))
    R = project_so3(M)
    assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    U, _, Vt = np.linalg.svd(M)
    R_ref = U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    assert np.allclose(R, R_ref)
    with pytest.raises(np.linalg.LinAlgError):
        lapack.solve(np.zeros((3, 3)), np.ones(3))


def _certificate_inputs(seed):
    est = WahbaEstimator(EstimatorConfig())
    cert = est._core.certifier
    _, meas = _stereo(seed)
    prob = _WahbaAdapter(est.lifter, None, _Checked(meas, 4), est._step)
    x = prob.local_step(None).x
    Q = as_dense(prob.Q)
    Qn = Q / q_scale_of(Q)
    m = len(cert.constraints.mats)
    MX = (cert._mats_rows @ x).reshape(m, len(x))
    return cert, prob, x, Qn, MX


@pytest.mark.parametrize("seed", range(3))
def test_qr_min_norm_multipliers_equal_lstsq(seed):
    cert, _, x, Qn, MX = _certificate_inputs(seed)
    b = np.random.default_rng(seed).normal(size=len(x))  # not in the range: a true LS problem
    y, N = cert._min_norm_multipliers(MX, b)
    y_ref = np.linalg.lstsq(MX.T, b, rcond=None)[0]
    assert np.allclose(y, y_ref, atol=1e-12 * np.abs(y_ref).max())
    assert np.abs(MX.T @ N).max() < 1e-12 and np.allclose(N.T @ N, np.eye(N.shape[1]))
    rank = np.linalg.matrix_rank(MX)
    assert N.shape[1] == MX.shape[0] - rank


def test_eigenbasis_barrier_steps_equal_a_direct_implementation():
    cert, _, x, Qn, MX = _certificate_inputs(7)
    y0, N = cert._min_norm_multipliers(MX, -(Qn @ x))
    H0 = cert._certificate_matrix(Qn, y0)
    mats = cert.constraints.mats
    n, k = len(x), N.shape[1]
    q, _ = np.linalg.qr(np.column_stack([x, np.eye(n)]))  # another complement basis
    U = q[:, 1:]
    S0 = U.T @ H0 @ U
    Sk = U.T @ np.tensordot(N.T, mats, axes=1) @ U
    S_all = np.concatenate([Sk, -np.eye(n - 1)[None]], axis=0)
    z = np.zeros(k)
    t = float(np.linalg.eigvalsh(S0)[0]) - 1e-3 * max(1.0, float(np.abs(S0).max()))
    kappa = (n - 1) / abs(t)
    expected = []
    for _ in range(3):
        e, V = np.linalg.eigh(S0 + np.tensordot(z, Sk, axes=1) - t * np.eye(n - 1))
        Wh = (V / np.sqrt(e)) @ V.T
        G = (Wh @ S_all @ Wh).reshape(k + 1, -1)
        grad = -G[:, ::n].sum(axis=1)
        grad[-1] -= kappa
        hess = G @ G.T
        den = Z_RADIUS**2 - z @ z
        grad[:k] += 2 * z / den
        hess[:k, :k] += 2 * np.eye(k) / den + 4 * np.outer(z, z) / den**2
        step = -np.linalg.solve(hess, grad)
        dec = -grad @ step
        alpha = 1.0 if dec < 0.25 else 1 / (1 + np.sqrt(dec))
        z, t = z + alpha * step[:k], t + alpha * step[-1]
        expected.append(N @ z)
        if dec < 1e-2:
            kappa *= 8
    gen = FamilySearch(H0, x, N, cert._mats_flat).candidates()
    for ref in expected:
        assert np.allclose(next(gen), ref, atol=1e-9 * np.abs(ref).max())


def test_fast_certificate_bound_never_exceeds_the_best_local_minimum():
    """Soundness of the fast path: on small instances with local minima, the estimate from the
    default start is certified with a lower bound <= the best of many local solutions (a proxy
    for the global optimum); from starts turned by pi about each camera axis, every certified
    estimate obeys the same bounds and every one stuck in a worse local minimum is rejected
    (and such minima are met)."""
    rejected_minima = 0
    for seed in range(6):
        gt, meas = simulate_stereo(np.random.default_rng(seed + 40), noise=0.5, n_landmarks=6)
        estimator = WahbaEstimator(EstimatorConfig(sdp_fallback=False))
        rng = np.random.default_rng(seed)
        costs = []
        for _ in range(30):
            init = Pose(C=random_rotation(rng), t=gt.t + rng.normal(size=3))
            costs.append(gauss_newton_se3(meas, init, max_iter=200).cost)
        best = min(costs)
        default = estimator.estimate(meas)
        assert default.certified, (seed, default.reason)
        turned = [
            Pose(C=exp_so3(np.pi * axis) @ gt.C, t=exp_so3(np.pi * axis) @ gt.t)
            for axis in np.eye(3)
        ]
        for est in [default] + [estimator.estimate(meas, init=init) for init in turned]:
            if est.certified:
                assert est.dual_cost <= best * (1 + 1e-6) + 1e-9, seed
                assert est.cost <= best * (1 + 1e-3) + 1e-9, seed
            elif est.cost > best * (1 + 1e-3) + 1e-9:
                rejected_minima += 1
    assert rejected_minima > 0, "no local minimum was reached: the check above proved nothing"


def test_local_certify_reports_infinite_svr_only_with_corank_one():
    _, meas = _stereo(8)
    e = WahbaEstimator(EstimatorConfig()).estimate(meas)
    assert e.certified and e.method.startswith("local_certify/") and e.svr == math.inf
    strict = EstimatorConfig(thresholds=TightnessThresholds(unique_eig_min=1e9))
    e2 = WahbaEstimator(strict).estimate(meas)
    assert e2.certified and math.isnan(e2.svr)


def test_shift_leaves_cost_and_certificate_invariant():
    _, meas = _stereo(9)
    cond = _Conditioned(meas, _Checked(meas, 4), shift="initial")
    pose = cond.initial_pose
    x = LIFTER.lift(pose)
    f0 = x @ cond.Q @ x
    original = cond.to_original(pose)
    cond.recentre(pose.t)
    x2 = LIFTER.lift(Pose(C=pose.C, t=np.zeros(3)))
    assert np.isclose(x2 @ cond.Q @ x2, f0, rtol=1e-12)
    back = cond.to_original(Pose(C=pose.C, t=np.zeros(3)))
    assert np.allclose(back.t, original.t, atol=1e-12)
    assert np.isclose(x2 @ cond.Q @ x2, LIFTER.get_Q(cond.meas) @ x2 @ x2, rtol=1e-10)
