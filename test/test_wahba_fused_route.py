"""The fused Wahba step's own certificate (kernels/wahba_fused.py judges its candidates with
kernels.certificate.judge_trial; estimators/wahba.py publishes the certified one from the packed
row through sdp.judge.Judge.publish) against the general route (sdp.certificate.Certifier with
its Python frame source) on the same data, and the faults the fused route must refuse."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_kernels import _spy  # counts of the fused decisions and hand-backs

from autotight_ros.estimators import EstimatorConfig, WahbaEstimator
from autotight_ros.kernels import wahba_fused as kf
from autotight_ros.problems.wahba import simulate_stereo
from autotight_ros.sdp.judge import h_scale

#: published numbers of the two routes agree to this (the same formulas; the candidates' eigen
#: decompositions differ in the last bits: dsyevd with / without vectors, BLAS orders)
REL = 1e-8


def _problems(n_problems: int, seed: int) -> list:
    """Random stereo problems: 4 ... 80 landmarks, noise 0.1 ... 30 px (the larger ones end in
    uncertified local solutions or the SDP fallback)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_problems):
        n = int(rng.choice((4, 5, 6, 8, 10, 12, 15, 20, 30, 50, 80)))
        noise = float(10.0 ** rng.uniform(-1.0, 1.5))
        out.append(simulate_stereo(rng, noise=noise, n_landmarks=n)[1])
    return out


def _general(config=None) -> WahbaEstimator:
    """The general route: the step's candidates are ignored, the certifier's own (Python) frame
    source, local multipliers and the rest decide."""
    est = WahbaEstimator(config or EstimatorConfig())
    assert est._step is not None
    est._step.has_frame = False
    return est


def _rel(a: float, b: float) -> float:
    if a == b or (math.isnan(a) and math.isnan(b)):
        return 0.0
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


def _compare(a, b, worst: dict) -> None:
    assert (a.status, a.certified, a.method, a.reason) == (
        b.status,
        b.certified,
        b.method,
        b.reason,
    )
    assert (a.pose is None) == (b.pose is None)
    assert (a.covariance is None) == (b.covariance is None)
    if a.pose is not None:
        assert np.allclose(a.pose.C, b.pose.C, rtol=0.0, atol=1e-12)
        assert np.allclose(a.pose.t, b.pose.t, rtol=REL, atol=1e-12)
    for f in ("cost", "dual_cost", "radius_pos_m", "radius_rot_deg"):
        r = _rel(float(getattr(a, f)), float(getattr(b, f)))
        worst[f] = max(worst.get(f, 0.0), r)
        assert r <= REL or abs(getattr(a, f) - getattr(b, f)) <= 1e-13, (f, a, b)
    assert a.rdg == pytest.approx(b.rdg, abs=1e-9, nan_ok=True)
    assert a.svr == b.svr or (math.isnan(a.svr) and math.isnan(b.svr))
    if a.covariance is not None:
        scale = float(np.max(np.abs(b.covariance)))
        r = float(np.max(np.abs(a.covariance - b.covariance))) / scale
        worst["covariance"] = max(worst.get("covariance", 0.0), r)
        assert r <= REL


def test_the_fused_certificate_is_the_general_routes_on_random_problems(monkeypatch):
    """300 random problems: the same status, flag, method and reason on both routes, published
    numbers (cost, lower bound, radius, covariance relative to its largest entry) within 1e-8;
    the fused step decides most certified poses itself (the rest: the local multipliers of
    the general route, e.g. few landmarks)."""
    counts = _spy(monkeypatch)
    fused, general = WahbaEstimator(EstimatorConfig()), _general()
    worst: dict = {}
    certified = 0
    for meas in _problems(300, seed=19):
        a, b = fused.estimate(meas), general.estimate(meas)
        _compare(a, b, worst)
        certified += a.certified
    assert certified > 150 and counts["decided"] > 0.6 * certified, (certified, counts)
    assert counts["handed_back"] == 0, counts
    print("worst relative differences:", worst)


def test_the_fused_route_refuses_a_verdict_with_the_round_off_allowance_zeroed(monkeypatch):
    """The kernel's round-off allowance of building Q scaled to zero (sigma margin and the
    scaling back): its verdict's numbers no longer match the judge's, so the fused route
    refuses every pose and the general route decides (the same estimates as without the
    fault)."""
    counts = _spy(monkeypatch)
    fused, general = WahbaEstimator(EstimatorConfig()), _general()
    fused._step.params[kf.P_SIGMA_MARGIN] = 0.0
    fused._step.params[kf.P_GAMMA_BACK] = 0.0
    worst: dict = {}
    for meas in _problems(40, seed=5):
        _compare(fused.estimate(meas), general.estimate(meas), worst)
    assert counts["decided"] == 0 and counts["handed_back"] > 10, counts


def test_the_fused_route_refuses_a_planted_wrong_multiplier(monkeypatch):
    """A wrong multiplier in the packed result (the bound's rho = y_0 / |A0| taken from a wrong
    |A0| inside the kernel, or a multiplier changed after the verdict): refused, the general
    route decides."""
    counts = _spy(monkeypatch)
    general = _general()
    fused = WahbaEstimator(EstimatorConfig())
    fused._step.params[kf.P_NORM0] *= 0.5  # rho doubled: an unsound bound if it were used
    worst: dict = {}
    problems = _problems(30, seed=6)
    certified = 0
    for meas in problems:
        # the kernel calls its rows inconsistent and stops there: the general route re-judges
        # them (with the right rho) and goes on with its other sources (same decisions, the
        # multipliers of another source may prove them)
        a, b = fused.estimate(meas), general.estimate(meas)
        assert (a.status, a.certified) == (b.status, b.certified)
        certified += a.certified
    assert counts["decided"] == 0 and certified > 10, (counts, certified)

    real = kf.local_certify_wahba

    def planted(*args):
        code, count, buf = real(*args)
        if code == kf.OK:
            ys = kf.unpack(buf, args[-3].shape[0], count)["ys"]  # views of buf
            ys[-1, 1] += 1e-3 * h_scale(ys[-1])  # after the verdict: scale_h moves
        return code, count, buf

    monkeypatch.setattr(kf, "local_certify_wahba", planted)
    counts["decided"] = counts["handed_back"] = 0
    fused = WahbaEstimator(EstimatorConfig())
    for meas in problems:
        _compare(fused.estimate(meas), general.estimate(meas), worst)
    assert counts["decided"] == 0 and counts["handed_back"] > 5, counts


def test_the_summation_margin_bounds_the_exact_scale():
    """h_scale is an upper bound of the exact 1 + sum |y_k| (math.fsum, correctly rounded) for
    any order of the terms, and exceeds the plain float sum by at most ~4 gamma_(m+1)."""
    rng = np.random.default_rng(7)
    for _ in range(2000):
        m = int(rng.integers(1, 60))
        y = rng.standard_normal(m) * 10.0 ** rng.uniform(-8, 8, m)
        exact = math.fsum([1.0, *np.abs(y).tolist()])
        bound = h_scale(y)
        assert bound >= exact
        assert bound <= exact * (1.0 + 8.0 * (m + 1) * 2.0**-53) + 1e-300
        assert h_scale(y[::-1].copy()) >= exact  # another summation order
