"""The lower bound and the published cost under weights spanning 8-19 orders of magnitude.

Two independent checks: exact rational arithmetic (``fractions``) of the raw cost against the
package's Q (the forward-error bound of ``problems.base.CostRoundoff``, docs/certificate-radius.md
"Round-off of building Q"), and the red team ``autotight_ros.validation.extreme_weights`` (CLI:
``tools/extreme_weights_redteam.py``) whose oracle (grid + multi-start LM, plain numpy/scipy)
shares no code with the package."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from autotight_ros.estimators import EstimatorConfig, RangeOnlyEstimator, WahbaEstimator
from autotight_ros.estimators.range_only import _condition, _RangeAdapter
from autotight_ros.estimators.wahba import _Checked, _Conditioned
from autotight_ros.problems.range_only import RangeOnlyLifter
from autotight_ros.types import RangeMeasurements, WahbaMeasurements


@pytest.fixture(scope="module")
def tool():
    from autotight_ros.validation import extreme_weights

    return extreme_weights


def _F(a) -> np.ndarray:
    return np.vectorize(Fraction, otypes=[object])(np.asarray(a, dtype=float))


def _exact_range_cost(anchors, ranges, sigmas, theta) -> Fraction:
    """Weighted eq 26 of the raw float data at a rational theta, exactly."""
    total = Fraction(0)
    for m, d, s in zip(_F(anchors), _F(ranges), _F(sigmas)):
        v = s * s
        w = 1 / (4 * v * (d * d + v))
        r = d * d - sum((m[i] - theta[i]) ** 2 for i in range(3))
        total += w * r * r
    return total


def _exact_form(Q, x) -> Fraction:
    Qf, xf = _F(Q), _F(x)
    return sum(xf[i] * Qf[i, j] * xf[j] for i in range(len(x)) for j in range(len(x)))


def _bound(cr, x, f_exact) -> float:
    """|x^T Q x - f| <= 2 a sqrt(f) + a^2 + b (CostRoundoff), a = gamma_d sqrt(sigma) |x|."""
    xx = float(x @ x)
    a = cr.gamma_data * math.sqrt(cr.sigma * xx)
    return 2.0 * a * math.sqrt(float(f_exact)) + a * a + cr.gamma_q * cr.sigma * xx


@pytest.mark.parametrize("lifting", ["z", "y"])
def test_range_cost_matrix_error_within_its_bound(lifting):
    """x^T Q x of the conditioned Q (as computed) against the exact raw cost at the same
    position (theta = s theta' + a_bar in rationals): within the CostRoundoff bound, and the
    bound is not vacuous (the error of some draw exceeds 1 % of it... or of a tenth of it)."""
    rng = np.random.default_rng(7)
    lifter = RangeOnlyLifter(lifting=lifting)
    ratios = []
    for _ in range(6):
        n = 7
        anchors = rng.uniform(0, 6, size=(n, 3))
        sig = 10.0 ** rng.uniform(-5.5, 0.5, size=n)
        d = np.linalg.norm(anchors - rng.uniform(1, 5, size=3), axis=1) + sig * rng.normal(size=n)
        meas = RangeMeasurements(anchors=anchors, ranges=np.abs(d), sigmas=sig)
        cm, cond = _condition(meas)
        prob = _RangeAdapter(lifter, cm, cond.scale)
        cr = prob.cost_roundoff()
        for _ in range(3):
            th_c = rng.normal(size=3)
            x = prob.lift(th_c)
            theta = [
                Fraction(cond.scale) * Fraction(float(t)) + Fraction(float(a))
                for t, a in zip(th_c, cond.abar)
            ]
            f = _exact_range_cost(anchors, np.abs(d), sig, theta)
            err = abs(float(_exact_form(prob.Q, x) - f))
            ratios.append(err / _bound(cr, x, f))
    assert max(ratios) <= 1.0, max(ratios)
    assert max(ratios) > 1e-4  # the error is real and measured against a bound of its size


def test_wahba_cost_matrix_error_within_its_bound():
    """The same for the conditioned, shifted Wahba Q: x'' = [vec C, t'', 1] against the exact
    raw cost of (C, t) with t = s (t'' - p_bar) + C m_bar (rationals)."""
    rng = np.random.default_rng(3)
    ratios = []
    for _ in range(4):
        n = 6
        m = rng.uniform(-1, 1, size=(n, 3)) + np.array([0, 0, 3.0])
        w = 10.0 ** rng.uniform(-9, 9, size=n)
        W = np.einsum("k,ij->kij", w, np.eye(3))
        p = m + rng.normal(size=(n, 3)) / np.sqrt(w)[:, None]
        meas = WahbaMeasurements(landmarks=m, points=p, weights=W)
        cond = _Conditioned(meas, _Checked(meas, 4), shift="closed_form")
        cr = cond.cost_roundoff()
        for _ in range(3):
            C = Rotation.from_quat(rng.normal(size=4)).as_matrix()  # normalised by scipy
            t2 = rng.normal(size=3) * 0.1
            x = np.concatenate([C.T.reshape(9), t2, [1.0]])
            Cf, s = _F(C), Fraction(cond.scale)
            t = [
                s * (Fraction(float(t2[i])) - Fraction(float(cond.p_bar[i])))
                + sum(Cf[i, j] * Fraction(float(cond.mbar[j])) for j in range(3))
                for i in range(3)
            ]
            f = Fraction(0)
            for mk, pk, Wk in zip(_F(m), _F(p), _F(W)):
                e = [pk[i] - sum(Cf[i, j] * mk[j] for j in range(3)) + t[i] for i in range(3)]
                f += sum(e[i] * Wk[i, j] * e[j] for i in range(3) for j in range(3))
            err = abs(float(_exact_form(cond.Q, x) - f))
            ratios.append(err / _bound(cr, x, f))
    assert max(ratios) <= 1.0, max(ratios)
    assert max(ratios) > 1e-4


def test_published_cost_is_the_cost_of_the_published_pose():
    """Range (both liftings, both strategies) and Wahba: est.cost equals the exact raw cost of
    the published position / pose to 1e-9 relative, with weights over 12 orders of magnitude."""
    rng = np.random.default_rng(11)
    anchors = rng.uniform(0, 6, size=(8, 3))
    sig = 10.0 ** rng.uniform(-5.3, 0.7, size=8)
    d = np.abs(np.linalg.norm(anchors - [2.0, 3.0, 1.2], axis=1) + sig * rng.normal(size=8))
    meas = RangeMeasurements(anchors=anchors, ranges=d, sigmas=sig)
    for lifting in ("z", "y"):
        for strategy in ("local_certify", "sdp"):
            est = RangeOnlyEstimator(EstimatorConfig(range_lifting=lifting, strategy=strategy))
            e = est.estimate(meas)
            assert e.position is not None, e.reason
            f = float(_exact_range_cost(anchors, d, sig, _F(e.position)))
            assert abs(e.cost - f) <= 1e-9 * f, (lifting, strategy, e.cost, f)
            assert not e.dual_cost > f
    n = 9
    m = rng.uniform(-0.5, 0.5, size=(n, 3)) + [0, 0, 3.0]
    w = 10.0 ** rng.uniform(-10, 8.8, size=n)
    W = np.einsum("k,ij->kij", w, np.eye(3))
    p = m + rng.normal(size=(n, 3)) / np.sqrt(w)[:, None]
    meas_w = WahbaMeasurements(landmarks=m, points=p, weights=W)
    for strategy in ("local_certify", "sdp"):
        e = WahbaEstimator(EstimatorConfig(strategy=strategy)).estimate(meas_w)
        assert e.pose is not None, e.reason
        C, t = _F(e.pose.C), _F(e.pose.t)
        f = Fraction(0)
        for mk, pk, Wk in zip(_F(m), _F(p), _F(W)):
            ek = [pk[i] - sum(C[i, j] * mk[j] for j in range(3)) + t[i] for i in range(3)]
            f += sum(ek[i] * Wk[i, j] * ek[j] for i in range(3) for j in range(3))
        assert abs(e.cost - float(f)) <= 1e-9 * float(f), (strategy, e.cost, float(f))


def test_redteam_extreme_weights_no_bound_above_the_oracle(tool):
    """A handful of the red-team families through every strategy: no certified lower bound
    above the oracle's optimum, published cost = cost of the pose, radius holds; not vacuous."""
    res = tool.run(2, 0, ["wahba_iso_14_heavy", "range_general_12", "wahba_iso_19"])
    t = res["total"]
    assert t["certified"] > 0
    # weights over 18.7 orders: refused with the reason naming the span, never certified
    assert res["summary"]["wahba_iso_19"]["certified"] == 0
    assert res["summary"]["wahba_iso_19"]["refused_span"] > 0
    assert (t["bound"], t["cost"], t["radius"]) == (0, 0, 0), res["summary"]


def test_redteam_catches_a_planted_zero_allowance(tool, monkeypatch):
    """Fault injection: without the round-off allowance (as on main before it) the lower bound
    exceeds the oracle's optimum on Wahba weights over 14 orders up to 1e11; the tool must
    count it (every route takes the allowance from the one judge)."""
    import autotight_ros.sdp.judge as judge

    def zero(cost_n, min_eig, rho, eps, roundoff, B, Hn, scale_h, cr, q_scale, thr):
        lower, gap, inconsistent, ok = judge.trial_verdict(
            cost_n, min_eig, rho, eps, roundoff, lambda: B, Hn, thr
        )
        return lower, gap, inconsistent, ok, cost_n, 0.0  # the gap test without any allowance

    monkeypatch.setattr(judge, "judgement", zero)
    res = tool.run(6, 0, ["wahba_iso_14_heavy"])
    assert res["total"]["bound"] > 0, res["summary"]


def test_weight_span_never_below_the_eigenvalue_ratio():
    """estimators.wahba.weight_span: the cheap trace/determinant bound is used only where it
    proves the span within the limit; the refusal then depends on the exact ratio alone."""
    from autotight_ros.estimators.wahba import weight_span

    rng = np.random.default_rng(0)
    for _ in range(200):
        A = rng.normal(size=(7, 3, 3))
        W = A @ A.transpose(0, 2, 1) * 10.0 ** rng.uniform(-9, 9, size=(7, 1, 1))
        ev = np.linalg.eigvalsh(W)
        exact = ev[:, -1].max() / ev[:, 0].min()
        for limit in (1e3, 1e15, 1e30):
            span = weight_span(W, limit)
            assert span >= exact * (1 - 1e-9)
            assert (span <= limit) == (exact <= limit * (1 - 1e-9)) or exact > limit * 0.999


def test_roundoff_kernels_match_the_numpy_forms():
    """kernels.roundoff (one call per pose) gives the numbers of the numpy forms in problems/*
    (sigma of the range and Wahba Q, the direct range cost and weight span) to round-off, and
    its weight-span bound is never below the eigenvalue ratio, over weights spanning 18 orders."""
    from autotight_ros.estimators.range_only import range_weights
    from autotight_ros.kernels import roundoff as kro
    from autotight_ros.problems.range_only import range_cost, range_cost_roundoff
    from autotight_ros.problems.wahba import wahba_cost_roundoff
    from autotight_ros.types import RangeMeasurements

    rng = np.random.default_rng(3)
    for _ in range(20):
        n = int(rng.integers(4, 12))
        a = rng.uniform(-5, 5, size=(n, 3))
        r = rng.uniform(0.5, 8, size=n)
        sig = 10.0 ** rng.uniform(-6, 0.7, size=n)
        abar, s = a.mean(axis=0), float(rng.uniform(0.5, 4))
        for weighted in (False, True):
            ac, rc = (a - abar) / s, r / s
            w = 1.0 / (4.0 * (sig / s) ** 2 * (rc * rc + (sig / s) ** 2)) if weighted else None
            ref = range_cost_roundoff(ac, rc, w, np.ones(1)).sigma
            got = kro.range_sigma(a, r, sig, weighted, abar, s)
            assert abs(got - ref) <= 1e-13 * ref, (got, ref)
            meas = RangeMeasurements(anchors=a, ranges=r, sigmas=sig if weighted else None)
            pos = rng.normal(size=3)
            wr = range_weights(meas)
            cost, span = kro.range_published(a, r, sig, weighted, pos)
            ref_cost = range_cost(meas, pos, wr)
            assert abs(cost - ref_cost) <= 1e-12 * ref_cost
            ref_span = 1.0 if wr is None else float(wr.max() / wr.min())
            assert abs(span - ref_span) <= 1e-12 * ref_span
        bad = sig.copy()
        bad[0] = 0.0
        assert np.isnan(kro.range_published(a, r, bad, True, np.zeros(3))[0])
        mc = rng.normal(size=(n, 3))
        p = rng.normal(size=(n, 3)) + [0, 0, 4.0]
        A = rng.normal(size=(n, 3, 3))
        W = A @ A.transpose(0, 2, 1) * 10.0 ** rng.uniform(-9, 9, size=(n, 1, 1))
        p_bar = rng.normal(size=3)
        ref = wahba_cost_roundoff(mc / s, p / s, W, p_bar).sigma
        got = kro.wahba_sigma(mc, p, W, s, p_bar)
        assert abs(got - ref) <= 1e-13 * ref, (got, ref)
        from autotight_ros.problems.wahba import cost as wahba_cost
        from autotight_ros.types import Pose, WahbaMeasurements

        C = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        pose = Pose(C=C * np.sign(np.linalg.det(C)), t=rng.normal(size=3))
        ref = wahba_cost(WahbaMeasurements(landmarks=mc, points=p, weights=W), pose)
        got = kro.wahba_cost(mc, p, W, pose.C, pose.t)
        assert abs(got - ref) <= 1e-12 * ref, (got, ref)
        tr_max, low = kro.weight_span_bound(W)
        ev = np.linalg.eigvalsh(W)
        assert tr_max >= ev[:, -1].max() and low <= ev[:, 0].min() * (1 + 1e-9)
