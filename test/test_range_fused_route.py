"""The range-only fix's own certificate (estimators/range_only._RangeAdapter._step_certificate:
the compiled step's min-norm candidate judged by sdp.judge.judgement, the rule of
kernels.certificate.judge_trial, and published through sdp.judge.Judge.publish) against the
general route (sdp.certificate.Certifier.certify on the same numbers) on random problems, and
the faults the fused route must refuse."""

from __future__ import annotations

import math

import numpy as np

from autotight_ros.estimators import EstimatorConfig, RangeOnlyEstimator
from autotight_ros.estimators import range_only as ro
from autotight_ros.types import RangeMeasurements


def _problems(n_problems: int, seed: int) -> list:
    """Random fixes: 4 ... 30 anchors, noise 1 mm ... 1 m, weighted and unweighted, every
    seventh with nearly coplanar anchors (mirror twins, uncertified, SDP fallbacks)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n_problems):
        n = int(rng.choice((4, 5, 6, 8, 10, 15, 30)))
        a = rng.uniform(-10.0, 10.0, (n, 3))
        if i % 7 == 0:
            a[:, 2] = rng.uniform(0.0, 1e-3, n)
        p = rng.uniform(-8.0, 8.0, 3)
        noise = float(10.0 ** rng.uniform(-3.0, 0.0))
        d = np.abs(np.linalg.norm(a - p, axis=1) + rng.normal(0.0, noise, n))
        sig = np.full(n, noise) if i % 2 else None
        out.append(RangeMeasurements(anchors=a, ranges=d, sigmas=sig))
    return out


def _spy(monkeypatch) -> dict:
    """Counts of the fused route's decisions ("decided") and hand-backs ("handed_back")."""
    counts = {"decided": 0, "handed_back": 0}
    real = ro._RangeAdapter._step_certificate

    def spy(self, *args):
        ok = real(self, *args)
        counts["decided" if ok else "handed_back"] += 1
        return ok

    monkeypatch.setattr(ro._RangeAdapter, "_step_certificate", spy)
    return counts


def _general() -> RangeOnlyEstimator:
    """The general route: the step's candidate judged in ``Certifier.certify``."""
    est = RangeOnlyEstimator(EstimatorConfig(constraints="primary"))
    assert est._step is not None
    est._step.fused = False
    return est


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def _compare(a, b) -> None:
    """The same decision and the same published numbers (the same arithmetic on both routes)."""
    assert (a.status, a.certified, a.method, a.reason) == (
        b.status,
        b.certified,
        b.method,
        b.reason,
    )
    assert (a.position is None) == (b.position is None)
    if a.position is not None:
        assert np.array_equal(a.position, b.position)
    for f in ("cost", "dual_cost", "rdg", "svr", "radius_pos_m"):
        assert _same(float(getattr(a, f)), float(getattr(b, f))), (f, a, b)
    assert (a.covariance is None) == (b.covariance is None)
    if a.covariance is not None:
        assert np.array_equal(a.covariance, b.covariance)


def test_the_fused_certificate_is_the_general_routes_on_random_problems(monkeypatch):
    """300 random fixes: the same status, flag, method, reason and numbers on both routes; the
    fused route decides most certified fixes itself."""
    counts = _spy(monkeypatch)
    fused, general = RangeOnlyEstimator(EstimatorConfig(constraints="primary")), _general()
    certified = 0
    for meas in _problems(300, seed=23):
        a, b = fused.estimate(meas), general.estimate(meas)
        _compare(a, b)
        certified += a.certified
    assert certified > 150 and counts["decided"] >= certified, (certified, counts)


def _faulted(monkeypatch, fault) -> None:
    real = ro.certified_fix

    def planted(*args):
        out = real(*args)
        return fault(out) if out[0] else out

    monkeypatch.setattr(ro, "certified_fix", planted)


def test_the_fused_route_refuses_a_zeroed_round_off_allowance(monkeypatch):
    """The step's sigma (the forward error of building Q) set to zero: never taken on trust by
    the fused route; every fix goes to the general route (the same estimates as the general
    route under the same fault)."""
    problems = _problems(40, seed=5)
    _faulted(monkeypatch, lambda out: out[:25] + (0.0,))
    counts = _spy(monkeypatch)
    fused, general = RangeOnlyEstimator(EstimatorConfig(constraints="primary")), _general()
    for meas in problems:
        _compare(fused.estimate(meas), general.estimate(meas))
    assert counts["decided"] == 0 and counts["handed_back"] > 20, counts


def test_the_fused_route_refuses_a_planted_wrong_multiplier(monkeypatch):
    """A multiplier changed after the compiled step built H from it (a y that does not give
    the H whose eigenvalues were judged): refused, the general route decides."""

    def wrong_y(out):
        y = out[9].copy()
        y[1] += 1e-3 * (1.0 + float(np.abs(y).sum()))
        return out[:9] + (y,) + out[10:]

    problems = _problems(40, seed=6)
    _faulted(monkeypatch, wrong_y)
    counts = _spy(monkeypatch)
    fused, general = RangeOnlyEstimator(EstimatorConfig(constraints="primary")), _general()
    for meas in problems:
        _compare(fused.estimate(meas), general.estimate(meas))
    assert counts["decided"] == 0 and counts["handed_back"] > 20, counts
