"""The compiled local step of a range-only fix (kernels/range_certificate.py, called by
estimators/range_only._RangeAdapter.local_step) against the Python stages it replaces (numpy Q,
start and Levenberg-Marquardt from Python, the certifier's own min-norm multipliers)."""

import numpy as np
import pytest
from scipy.linalg import lapack as scipy_lapack

from autotight_ros.estimators import EstimatorConfig, RangeOnlyEstimator
from autotight_ros.estimators.range_only import _RangeAdapter, _RangeStepKernel
from autotight_ros.types import InvalidMeasurement, RangeMeasurements, Status


def _cases(seed=5):
    """(measurements, init, kind): generic, near-coplanar, coplanar (mirror twin), far outside
    the anchors, 4..40 anchors, weighted and unweighted, good and bad starts."""
    rng = np.random.default_rng(seed)
    out = []
    for n in (4, 5, 8, 16, 40):
        for k in range(24):
            a = rng.uniform(-5, 5, (n, 3))
            p = rng.uniform(-5, 5, 3)
            kind = ("generic", "nearly_flat", "flat", "far")[k % 4]
            if kind == "nearly_flat":
                a[:, 2] = rng.normal(0.0, 1e-3, n)
            elif kind == "flat":
                a[:, 2] = 0.0
                p[2] = 0.3
            elif kind == "far":
                p *= 30.0
            noise = (0.0, 0.01, 0.1, 1.0)[(k // 4) % 4]
            d = np.abs(np.linalg.norm(a - p, axis=1) + rng.normal(0.0, noise + 1e-12, n))
            sig = np.full(n, noise + 0.01) if k % 3 == 0 else None
            init = p + rng.normal(0.0, 4.0, 3) if k % 5 == 0 else None
            out.append((RangeMeasurements(anchors=a, ranges=d, sigmas=sig), init, kind))
    return out


def _general(est, meas, init):
    step, est._step = est._step, None
    try:
        return est.estimate(meas, init=init)
    finally:
        est._step = step


def _evaluated(est, meas, init):
    """The compiled step's min-norm candidate, or its certificate when it was certified there
    (None: the certifier computes its own, or the Python start ran; "invalid": the data were
    refused)."""
    arrays = _RangeStepKernel.arrays(meas)
    if arrays is None:
        return "invalid"
    ini = None if init is None else np.asarray(init, dtype=float).reshape(-1)
    prob = _RangeAdapter(est.lifter, None, 1.0, meas, est._step, arrays, ini)
    try:
        step = prob.local_step(ini)
        return step.evaluated if step.certificate is None else step.certificate
    except InvalidMeasurement:
        return "invalid"


def test_pivoted_qr_kernel_matches_lapack_and_lstsq():
    from autotight_ros.kernels.range_certificate import pivoted_qr_min_norm

    rng = np.random.default_rng(3)
    for m, n in ((1, 5), (2, 5), (3, 5), (5, 5), (2, 2)):
        for _ in range(20):
            MX = rng.normal(size=(m, n)) * rng.uniform(1e-3, 1e3, size=(1, n))
            b = rng.normal(size=n)
            y, d, ok = pivoted_qr_min_norm(MX, b)
            assert ok
            qr = scipy_lapack.dgeqp3(MX.copy())[0]
            assert np.allclose(d, np.abs(qr.diagonal()), rtol=1e-10)
            assert np.allclose(y, np.linalg.lstsq(MX.T, b, rcond=None)[0], rtol=1e-8, atol=1e-10)


def test_compiled_step_takes_the_python_stages_decisions():
    est = RangeOnlyEstimator(EstimatorConfig(strategy="local_certify"))
    assert est._step is not None
    answered = rejected = 0
    kinds = set()
    for meas, init, kind in _cases():
        ref = _general(est, meas, init)
        got = est.estimate(meas, init=init)
        if meas.sigmas is None and abs(ref.cost) < 1e-8 and "mirror" in ref.reason + got.reason:
            # noise-free, unweighted: the mirror test divides by the residual variance
            # cost / (N - 3), a round-off-sized number of either sign; any two implementations
            # may differ there
            continue
        assert (got.status, got.certified, got.method) == (ref.status, ref.certified, ref.method)
        decided_locally = got.method not in ("local_certify/sdp_fallback", "sdp")
        if _evaluated(est, meas, init) is None or not decided_locally:
            continue  # the SDP's numbers follow from Q to round-off (the decisions above)
        if not (got.certified or "mirror" in got.reason):
            continue
        answered += 1
        kinds.add(kind)
        rejected += not got.certified
        assert got.reason == ref.reason
        assert np.allclose(got.position, ref.position, atol=1e-9)
        assert got.cost == pytest.approx(ref.cost, rel=1e-8, abs=1e-8)  # noise-free: round-off
        assert got.dual_cost == pytest.approx(ref.dual_cost, rel=1e-6, abs=1e-8)
        assert got.svr == ref.svr or (np.isnan(got.svr) and np.isnan(ref.svr))
        # radius = sqrt(round-off-sized gap / lambda_2) + ...: agrees to round-off of that gap
        assert got.radius_pos_m == pytest.approx(ref.radius_pos_m, rel=2e-2)
        assert (got.covariance is None) == (ref.covariance is None)
        if got.covariance is not None and (meas.sigmas is not None or ref.cost > 1e-6):
            # (unweighted, noise-free: scaled by cost / (N - 3), a round-off-sized number)
            assert np.allclose(got.covariance, ref.covariance, rtol=1e-6, atol=1e-12)
    # certified fixes and mirror ambiguities; flat anchors (linear_trilateration start) and the
    # far fixes (radius above the threshold) are decided by the later stages
    assert answered > 35 and rejected > 5
    assert {"generic", "nearly_flat"} <= kinds


def test_compiled_step_refuses_bad_data_and_leaves_the_coplanar_start_to_python():
    est = RangeOnlyEstimator(EstimatorConfig(strategy="local_certify"))
    for meas, init, kind in _cases(seed=11):
        ref = _general(est, meas, init)
        got = est.estimate(meas, init=init)
        assert (got.status, got.certified, got.method) == (ref.status, ref.certified, ref.method)
        if kind == "flat" and init is None:
            assert _evaluated(est, meas, init) is None  # coplanar: linear_trilateration start
    rng = np.random.default_rng(2)
    a = rng.uniform(-5, 5, (6, 3))
    d = np.linalg.norm(a - 1.0, axis=1)
    for meas in (
        RangeMeasurements(a, np.where(np.arange(6) == 2, np.nan, d)),
        RangeMeasurements(a, np.where(np.arange(6) == 2, -1.0, d)),
        RangeMeasurements(a, d, sigmas=np.array([0.1, 0.1, 0.0, 0.1, 0.1, 0.1])),
        RangeMeasurements(a, d, sigmas=np.ones(5)),
        RangeMeasurements(a[:, :2], d),
    ):
        assert _evaluated(est, meas, None) == "invalid"
        assert est.estimate(meas).status == Status.INVALID_INPUT
    assert est.estimate(RangeMeasurements(a[:3], d[:3])).status == Status.INVALID_INPUT
    assert est.estimate(RangeMeasurements(a, d), init=np.ones(2)).status == Status.INVALID_INPUT
    three = RangeOnlyEstimator(EstimatorConfig(strategy="local_certify", min_measurements=3))
    e = three.estimate(RangeMeasurements(a[:3], d[:3]))
    assert not e.certified and "only 3 ranges" in e.reason


def test_compiled_step_is_not_built_where_it_does_not_apply():
    assert RangeOnlyEstimator(EstimatorConfig(strategy="sdp"))._step is None
    assert RangeOnlyEstimator(EstimatorConfig(range_lifting="y"))._step is None
    assert RangeOnlyEstimator(EstimatorConfig())._step is not None


def test_cheap_start_and_mirror_tests_agree_with_lapack():
    from autotight_ros.kernels.radius import mirror_through_plane
    from autotight_ros.kernels.range_certificate import _mirror_start, _scatter_well_conditioned

    rng = np.random.default_rng(8)
    for k in range(200):
        pts = rng.normal(size=(int(rng.integers(4, 30)), 3))
        pts[:, k % 3] *= 10.0 ** -rng.uniform(0, 12)  # flat to isotropic
        if k % 7 == 0:
            pts[:, (k + 1) % 3] = pts[:, k % 3] * (1 + 1e-9)  # two equal small directions
        S = (pts - pts.mean(0)).T @ (pts - pts.mean(0))
        for rcond in (1e-9, 1e-4):
            dd = np.linalg.eigvalsh(S)
            assert _scatter_well_conditioned(S, rcond) == (dd[0] > rcond * dd[2])
        p = rng.normal(size=3) * 3
        assert np.allclose(_mirror_start(pts, p), mirror_through_plane(pts, p), atol=1e-9)
