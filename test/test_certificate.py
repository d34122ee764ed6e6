"""Certificates (paper 000 eq 9 / VII-C): sound, global solutions certified, local minima rejected."""

import numpy as np
import pytest

from autotight_ros.estimators import EstimatorConfig, RangeOnlyEstimator, WahbaEstimator
from autotight_ros.geometry.so3 import exp_so3
from autotight_ros.local.range_gn import gauss_newton_range
from autotight_ros.local.wahba_gn import gauss_newton_se3
from autotight_ros.problems.range_only import RangeOnlyLifter, condition_ranges
from autotight_ros.problems.wahba import WahbaLifter, condition_wahba, simulate_stereo
from autotight_ros.sdp import Certifier, certified_lower_bound, certify
from autotight_ros.sim.local_minima import range_local_minimum_instance
from autotight_ros.types import Pose

LIFTER = WahbaLifter()
A0 = LIFTER.get_A0()
AS = LIFTER.get_A_primary() + LIFTER.analytic_redundant_constraints(independent=True)


def _local_minimum(seed=0):
    """Stereo instance and a GN start rotated by 0.9 pi about the optical axis: GN converges to a
    stationary point with ~20x the global cost (paper 000 VIII: wrong-orientation minima)."""
    rng = np.random.default_rng(seed)
    gt, meas = simulate_stereo(rng, noise=1.0, n_landmarks=10)
    cm, cond = condition_wahba(meas)
    good = gauss_newton_se3(cm, cond.to_conditioned(gt))
    bad_init = cond.to_conditioned(Pose(C=exp_so3(0.9 * np.pi * np.eye(3)[2]) @ gt.C, t=gt.t))
    bad = gauss_newton_se3(cm, bad_init, max_iter=200)
    return gt, meas, cm, good, bad, bad_init


def test_lower_bound_is_valid_for_any_multipliers():
    """-rho - max(0, -lambda_min) B <= f(x) for random multipliers and feasible x (the soundness
    argument of certificate.py)."""
    rng = np.random.default_rng(1)
    _, meas = simulate_stereo(rng, noise=1.0, n_landmarks=6)
    Q = LIFTER.get_Q(condition_wahba(meas)[0])
    mats = [A0.toarray()] + [A.toarray() for A in AS]
    for _ in range(20):
        y = rng.normal(size=len(mats)) * 10
        H = Q + np.tensordot(y, np.array(mats), axes=1)
        poses = [LIFTER.sample_theta(rng) for _ in range(20)]
        xs = [LIFTER.lift(p) for p in poses]
        B = max(x @ x for x in xs)
        lower, _ = certified_lower_bound(H, y[0], B)
        assert all(x @ Q @ x >= lower - 1e-9 * abs(lower) for x in xs)


def test_global_certified_local_rejected_wahba():
    gt, meas, cm, good, bad, _ = _local_minimum(0)
    assert bad.cost > 5 * good.cost  # a genuine local minimum
    Q = LIFTER.get_Q(cm)
    certifier = Certifier(A0, AS)
    c_good = certifier.certify(Q, LIFTER.lift(good.pose), x_norm_sq_bound=1e4)
    c_bad = certifier.certify(Q, LIFTER.lift(bad.pose), x_norm_sq_bound=1e4)  # eps-SDP included
    assert c_good.certified and c_good.rdg <= 1e-3
    assert c_good.dual_cost <= c_good.cost * (1 + 1e-9)
    assert not c_bad.certified and c_bad.rdg > 0.5  # the gap is most of its cost
    assert c_bad.dual_cost <= good.cost * (1 + 1e-6)  # its bound is still valid


def test_estimator_rejects_local_minimum_and_falls_back():
    gt, meas, _, _, _, bad_init = _local_minimum(0)
    cond = condition_wahba(meas)[1]
    init = cond.to_original(bad_init)
    no_fallback = WahbaEstimator(EstimatorConfig(sdp_fallback=False)).estimate(meas, init=init)
    assert no_fallback.status == "not_certified" and not no_fallback.certified
    est = WahbaEstimator(EstimatorConfig()).estimate(meas, init=init)
    assert est.certified and est.method == "local_certify/sdp_fallback"
    assert est.cost < no_fallback.cost / 5
    assert np.linalg.norm(est.position - gt.position) < 0.5


def test_infeasible_candidate_not_certified():
    rng = np.random.default_rng(2)
    _, meas = simulate_stereo(rng, noise=1.0, n_landmarks=8)
    cm = condition_wahba(meas)[0]
    Q = LIFTER.get_Q(cm)
    x = LIFTER.lift(gauss_newton_se3(cm).pose)
    x[:9] *= 1.01  # C no longer orthogonal
    cert = certify(Q, A0, AS, x)
    assert not cert.certified and "infeasible" in cert.reason


def test_range_only_local_minimum_rejected():
    meas, bad_init = range_local_minimum_instance(seed=0)
    lifter = RangeOnlyLifter(lifting="z")
    cm, cond = condition_ranges(meas)
    bad = gauss_newton_range(cm, init=cond.to_conditioned(bad_init))
    Q = lifter.get_Q(cm)
    cert = certify(
        Q,
        lifter.get_A0(),
        lifter.get_A_primary(),
        lifter.lift(bad.position[None]),
        x_norm_sq_bound=1e6,
    )
    assert not cert.certified
    est = RangeOnlyEstimator(EstimatorConfig(constraints="primary")).estimate(meas, init=bad_init)
    assert est.certified and est.cost < range_cost_of(meas, bad.position, cond)


def range_cost_of(meas, pos_c, cond):
    from autotight_ros.problems.range_only import range_cost

    return range_cost(meas, cond.to_original(pos_c))


@pytest.mark.parametrize("seed", range(3))
def test_least_squares_certificate_matches_sdp_bound(seed):
    """Where the fast certificate succeeds its bound agrees with the SDP optimum."""
    from autotight_ros.sdp import FastSdpSolver

    rng = np.random.default_rng(seed + 10)
    _, meas = simulate_stereo(rng, noise=0.5, n_landmarks=20)
    cm = condition_wahba(meas)[0]
    Q = LIFTER.get_Q(cm)
    x = LIFTER.lift(gauss_newton_se3(cm).pose)
    sdp = FastSdpSolver(A0, AS).solve(Q)
    cert = Certifier(A0, AS).certify(Q, x, x_norm_sq_bound=1e4, multipliers=(sdp.rho, sdp.lam))
    assert cert.certified
    assert abs(cert.dual_cost - sdp.dual_cost) <= 1e-4 * abs(sdp.dual_cost)


def test_constraint_set_is_built_once_per_solver_core(monkeypatch):
    """SolverCore builds the conditioned constraint set once and shares it between the SDP
    solver and the certifier (the same object, not an equal copy)."""
    from autotight_ros.estimators.core import SolverCore
    from autotight_ros.sdp.conditioning import ConstraintSet

    calls = []
    original = ConstraintSet.build.__func__

    def counting(cls, A0_, As_):
        calls.append(1)
        return original(cls, A0_, As_)

    monkeypatch.setattr(ConstraintSet, "build", classmethod(counting))
    core = SolverCore(A0, AS, EstimatorConfig())
    assert len(calls) == 1
    assert core.sdp.constraints is core.certifier.constraints is core.constraints
    assert core.certifier.judge.constraints is core.constraints


def test_the_gap_rule_is_one_function_for_python_and_kernels():
    """sdp.judge.trial_verdict and the fused kernel's verdict (kernels.certificate.judge_trial,
    here without any round-off allowance) are the same rule: on random inputs around the
    thresholds they agree, and the verdict matches the rule written out here (independent
    arithmetic)."""
    from autotight_ros.kernels import certificate as kc
    from autotight_ros.sdp.judge import trial_verdict
    from autotight_ros.sdp.settings import TightnessThresholds

    thr = TightnessThresholds()
    rng = np.random.default_rng(4)
    agree = certified = 0
    for _ in range(400):
        cost = abs(rng.normal()) * 10.0 ** rng.integers(-8, 2)
        min_eig = rng.normal() * 10.0 ** rng.integers(-14, -4)
        rho = -cost + rng.normal() * thr.rdg_max * cost * 2
        eps = abs(rng.normal()) * thr.eps_max * 2
        rnd = abs(rng.normal()) * 1e-12
        B = 4.0 + abs(rng.normal())
        lower, gap, inconsistent, ok = trial_verdict(
            cost, min_eig, rho, eps, rnd, lambda: B, None, thr
        )
        hint = kc.judge_trial(
            cost,
            min_eig,
            rho,
            eps,
            rnd,
            B,
            0.0,
            1.0,
            cost,
            0.0,
            0.0,
            0.0,
            thr.rdg_max,
            thr.eps_max,
            thr.rdg_floor_rel,
        )[3]
        expect_lower = -rho - max(0.0, -min_eig) * B
        expect_gap = (cost - expect_lower) / max(abs(cost), thr.rdg_floor_rel)
        expect = expect_gap <= thr.rdg_max and eps <= thr.eps_max and not expect_lower > cost + rnd
        assert lower == pytest.approx(expect_lower, rel=1e-15, abs=1e-300)
        assert ok == expect == hint
        agree += 1
        certified += ok
    assert agree == 400 and 0 < certified < 400
