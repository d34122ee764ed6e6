"""Compiled kernels (autotight_ros/kernels), the one implementation of the per-pose formulas,
against independent numpy oracles (test/numpy_oracles.py, test/ipm_oracle.py, numpy / LAPACK),
and the estimators' decisions against the decisions recorded before the numpy mode was removed
(test/backend_decisions.py)."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import numpy_oracles as oracle
import pytest

from autotight_ros.estimators import EstimatorConfig, WahbaEstimator
from autotight_ros.estimators.wahba import _Checked, _Conditioned, _WahbaAdapter
from autotight_ros.local import q_solvers
from autotight_ros.problems.wahba import simulate_stereo
from autotight_ros.sdp.conditioning import q_scale_of
from autotight_ros.sdp.covariance import fim_covariance
from autotight_ros.sdp.multiplier_search import Z_RADIUS, FamilySearch

ROOT = Path(__file__).resolve().parent.parent


def _instances(count=6, sizes=(5, 20, 100)):
    rng = np.random.default_rng(7)
    return [simulate_stereo(rng, noise=1.0, n_landmarks=n)[1] for n in sizes for _ in range(count)]


def test_newton_kernel_follows_the_numpy_iteration():
    for meas in _instances():
        cond = _Conditioned(meas, _Checked(meas, 4), shift="initial")
        for start in cond.initial_poses:
            C1, t1, f1, it1, ok1 = oracle.gauss_newton_wahba_q(cond.Q, start.C, start.t)
            C2, t2, f2, it2, ok2 = q_solvers.gauss_newton_wahba_q(cond.Q, start.C, start.t)
            assert (it1, ok1) == (it2, ok2)
            assert np.allclose(C1, C2, atol=1e-12) and np.allclose(t1, t2, atol=1e-12)
            assert f2 == pytest.approx(f1, rel=1e-12, abs=1e-14)


def test_cost_matrix_closed_form_and_validation_kernels_match_numpy():
    from autotight_ros.kernels import wahba_terms as kw

    for meas in _instances(3):
        m, p, W = meas.landmarks, meas.points, meas.weights
        Q = oracle.wahba_cost_matrix(m, p, W)
        assert np.allclose(kw.wahba_cost_matrix(m, p, W), Q, rtol=1e-13, atol=1e-12 * abs(Q).max())
        w = oracle.scalar_weights(W)
        C_ref, t_ref = oracle.procrustes(m, p, w / w.sum())
        status, C, t = kw.closed_form(m, p, W)
        assert status == 0 and np.allclose(C, C_ref, atol=1e-12) and np.allclose(t, t_ref)
        pd, Ws, mbar, mc, ev = kw.checked_terms(m, p, W)
        assert pd and np.allclose(mbar, m.mean(axis=0))
        assert np.allclose(ev, np.linalg.eigvalsh((m - m.mean(0)).T @ (m - m.mean(0))))
        bad = W.copy()
        bad[2] = np.diag([1.0, -1e-3, 1.0])
        assert not kw.checked_terms(m, p, bad)[0]
        assert kw.closed_form(m, p, -W)[0] == 1


def test_information_kernel_is_the_fisher_covariance():
    from autotight_ros.kernels import wahba_terms as kw

    for meas in _instances(2):
        cond = _Conditioned(meas, _Checked(meas, 4), shift="initial")
        pose = cond.to_original(cond.initial_pose)
        L = oracle.conditioned_chart_jacobian(cond, pose)
        assert np.allclose(kw.chart_jacobian(pose.C, pose.t, cond.mbar, cond.scale), L)
        _, w, cov = kw.information(cond.Q, pose.C, pose.t, cond.mbar, cond.scale)
        assert np.allclose(cov, fim_covariance(cond.Q, L), rtol=1e-9, atol=1e-15)
        assert np.allclose(w, np.linalg.eigvalsh(L.T @ cond.Q @ L), rtol=1e-9)


def test_frame_kernels_reproduce_the_rotation_frame_candidates():
    from autotight_ros.kernels import certificate as kc

    est = WahbaEstimator(EstimatorConfig())
    cert = est._core.certifier
    fr = cert._frame
    assert fr is not None
    for meas in _instances(3):
        ad = _WahbaAdapter(est.lifter, None, _Checked(meas, 4), est._step)
        x = ad.local_step(None).x
        Qn = ad.Q / q_scale_of(ad.Q)
        S0_ref, y0c, R = oracle.frame_search(fr, Qn, x)
        search = FamilySearch.from_compressed(S0_ref, fr.N0, fr.Sk_rows)
        expected = [oracle.frame_to_original(fr, y0c + dz, R) for dz in search.candidates(3)]
        ok, S0, y0k, Rk, e, V = kc.frame_setup(Qn, x, fr.Ur, fr.P0, fr._Mc)
        assert ok and np.allclose(y0k, y0c, atol=1e-12) and np.allclose(Rk, R)
        assert np.allclose(e, search.compressed_eigh[0], atol=1e-12)
        t, kappa, e = kc.family_start(S0, e)
        z, got = np.zeros(fr.N0.shape[1]), []
        for it in range(3):
            go, z, t, kappa = kc.family_step(S0, fr.Sk_rows, z, t, kappa, e, V, it, Z_RADIUS)
            if not go:
                break
            got.append(kc.to_original(y0k + fr.N0 @ z, Rk, fr._mats_flat, fr._span_pinv))
        assert len(got) == len(expected) > 0
        for a, b in zip(expected, got):
            assert np.allclose(a, b, rtol=1e-9, atol=1e-11 * np.abs(a).max())
        H, eps, ev = kc.evaluate(Qn, x, got[0], cert._mats_flat)
        H_ref = cert._certificate_matrix(Qn, got[0])
        assert np.allclose(H, H_ref, atol=1e-14)
        assert eps == pytest.approx(np.abs(H_ref @ x).max(), abs=1e-15)
        assert np.allclose(ev, np.linalg.eigvalsh(H_ref), atol=1e-14)


@pytest.mark.parametrize("backend", ["fortran", "numpy"])
def test_a_backend_other_than_the_kernels_is_an_error(backend):
    """One implementation: the removed numpy mode is refused, not silently ignored."""
    env = {**os.environ, "AUTOTIGHT_BACKEND": backend, "PYTHONPATH": str(ROOT)}
    res = subprocess.run(
        [sys.executable, "-c", "import autotight_ros.kernels"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode != 0 and "AUTOTIGHT_BACKEND" in res.stderr


def test_range_kernels_follow_the_numpy_solver_and_covariance():
    from autotight_ros.estimators.range_only import RangeOnlyEstimator, _condition, _RangeAdapter
    from autotight_ros.kernels.range_newton import information_z
    from autotight_ros.problems.range_only import RangeOnlyLifter

    est = RangeOnlyEstimator()
    rng = np.random.default_rng(11)
    lifter = RangeOnlyLifter(n_positions=1, lifting="z", d=3)
    for n in (4, 8, 16):
        for _ in range(5):
            _, meas = lifter.simulate(rng, noise=0.05, n_anchors=n)
            ad = _RangeAdapter(est.lifter, _condition(meas[0])[0])
            for start in (ad._initial_position(), np.array([4.0, -3.0, 2.0])):
                a = oracle.levenberg_marquardt_range_q(ad.Q, start)
                b = q_solvers.levenberg_marquardt_range_q(ad.Q, start)
                assert a[2:] == b[2:] and np.allclose(a[0], b[0], atol=1e-12)
            th = a[0]
            L = np.zeros((5, 3))
            L[1:4] = np.eye(3)
            L[4] = 2.0 * th
            ev, cov = information_z(ad.Q, th)
            assert np.allclose(cov, fim_covariance(ad.Q, L), rtol=1e-9)


def test_estimate_many_equals_one_estimate_per_pose():
    from autotight_ros.types import WahbaMeasurements

    est = WahbaEstimator(EstimatorConfig())
    meas = _instances(2, sizes=(8, 20))
    bad = WahbaMeasurements(meas[0].landmarks[:2], meas[0].points[:2], meas[0].weights[:2])
    batch = est.estimate_many(meas + [bad], stamps=list(range(len(meas) + 1)))
    for m, e, stamp in zip(meas + [bad], batch, range(len(meas) + 1)):
        one = est.estimate(m, stamp=stamp)
        assert (e.status, e.certified, e.stamp) == (one.status, one.certified, stamp)
        if e.pose is not None:
            assert np.allclose(e.pose.t, one.pose.t) and np.allclose(e.pose.C, one.pose.C)
    assert batch[-1].status == "invalid_input"
    with pytest.raises(ValueError):
        est.estimate_many(meas, inits=[None])


def test_radius_and_mirror_kernels_match_the_numpy_functions():
    """kernels/radius.py against the numpy oracles of the radius and of the mirror reflection,
    on certificate matrices of real candidates and on the cases where nothing can be proved."""
    from autotight_ros.kernels import radius as kr
    from autotight_ros.linalg import lapack
    from autotight_ros.sdp.radius import ROUNDOFF_TOL as TOL

    lifted_radius = oracle.lifted_radius

    def mirror_through_plane(points, p):
        c = points.mean(axis=0)
        normal = np.linalg.svd(points - c)[2][-1]
        return p - 2.0 * float((p - c) @ normal) * normal

    est = WahbaEstimator(EstimatorConfig())
    cert = est._core.certifier
    cases = []
    for meas in _instances(2):
        ad = _WahbaAdapter(est.lifter, None, _Checked(meas, 4), est._step)
        x = ad.local_step(None).x
        Qn = ad.Q / q_scale_of(ad.Q)
        MX = (cert._mats_rows @ x).reshape(-1, len(x))  # row k = M_k x, as certify builds it
        y, _ = cert._min_norm_multipliers(MX, -Qn @ x)
        H = cert._certificate_matrix(Qn, y)
        cost = float(x @ Qn @ x)
        rho = float(y[0] / cert.constraints.norms[0])
        scale = 1.0 + float(np.abs(y).sum())
        for B in (float(x @ x), 1e3, float("inf"), 0.0, float("nan")):
            cases.append((H, x, cost, rho, cert.h_index, B, scale))
    rng = np.random.default_rng(3)
    for shift in (1.0, -0.01, -5.0):  # positive definite, slightly and clearly indefinite
        A = rng.standard_normal((13, 13))
        H = A @ A.T / 13 + shift * np.eye(13)
        x = rng.standard_normal(13)
        cases.append((H, x, 0.3, -0.2, 12, 40.0, 2.0))
        cases.append((H, x, 0.3, -0.2, 12, 40.0, 1e14))  # round-off swamps l_2: inf
    for H, x, cost, rho, h, B, scale in cases[::5]:  # the inconsistency allowance of certify
        y = rng.standard_normal(len(cert.constraints.mats))
        n, m = len(x), len(y)
        viol = (cert._mats_rows @ x).reshape(m, n) @ x
        viol[0] -= cert._h_target
        ref = float(np.abs(y) @ np.abs(viol)) + TOL * (1.0 + np.abs(y).sum()) * (
            1.0 + x @ x + abs(cost)
        )
        got = kr.roundoff(cert._mats_rows, x, cert._h_target, y, cost, TOL)
        assert got == pytest.approx(ref, rel=1e-12)
    for _ in range(5):
        A = rng.standard_normal((6, 6))
        cov = A @ A.T
        assert kr.max_rotation_variance(cov) == pytest.approx(
            np.linalg.eigvalsh(cov[3:, 3:])[-1], rel=1e-12
        )
    cov[4, 4] = np.inf
    assert np.isnan(kr.max_rotation_variance(cov))
    finite = 0
    for H, x, cost, rho, h, B, scale in cases:
        w, V = lapack.eigh(H)
        ref = lifted_radius(w, V, x, cost, rho, h, B, scale)
        got = kr.eigh_radius(H, x, cost, rho, h, B, scale, TOL)
        if np.isfinite(ref):
            finite += 1
            assert got == pytest.approx(ref, rel=1e-9)
        else:
            assert got == ref == float("inf")
    assert 0 < finite < len(cases)
    bad = cases[0][0].copy()
    bad[0, 1] = np.nan
    assert kr.eigh_radius(bad, cases[0][1], 0.1, 0.0, 0, 1.0, 1.0, TOL) == float("inf")
    for n in (3, 4, 8, 30):
        pts = rng.standard_normal((n, 3)) * [5.0, 4.0, 0.3 if n > 3 else 1.0]
        p = rng.standard_normal(3)
        assert np.allclose(
            kr.mirror_through_plane(pts, p), mirror_through_plane(pts, p), atol=1e-12
        )


def test_a_violated_lift_is_reported_not_raised_under_the_compiled_preamble():
    """The compiled preamble returns only max |x^T A x - b|; naming the violated constraint of a
    lift (x_is_lift=True) must still work (a fuzz case once raised UnboundLocalError here)."""
    est = WahbaEstimator(EstimatorConfig())
    cert = est._core.certifier
    meas = _instances(1, sizes=(20,))[0]
    ad = _WahbaAdapter(est.lifter, None, _Checked(meas, 4), est._step)
    x = ad.local_step(None).x.copy()
    x[:9] *= 1.5  # the rotation block is no longer orthogonal
    res = cert.certify(ad.Q, x, x_is_lift=True, use_sdp=False)
    assert not res.certified and res.inconsistent
    assert "constraints are wrong: constraint" in res.reason


def _fused_problems():
    """Problems for the fused path: sizes 4..500, noise up to 20 px (frame candidates fail, the
    general path decides), near-collinear and coplanar landmarks, planted local minima."""
    from autotight_ros.sim.degenerate import squeezed_wahba_instance
    from autotight_ros.sim.local_minima import wahba_local_minimum_instance

    rng = np.random.default_rng(23)
    out = []
    for n in (4, 5, 7, 11, 12, 20, 60, 500):
        for noise in (0.3, 1.0, 5.0, 20.0):
            out.append(simulate_stereo(rng, noise=noise, n_landmarks=n)[1])
    for n, spread in ((6, 1e-4), (20, 1e-3), (20, 0.03), (15, 0.0), (40, 0.0)):
        out.append(squeezed_wahba_instance(rng, n, spread)[1])
    out += [wahba_local_minimum_instance(seed)[0] for seed in range(3)]
    return out


def _same_estimate(a, b):
    assert (a.status, a.certified, a.method, a.reason) == (
        b.status,
        b.certified,
        b.method,
        b.reason,
    )
    assert (a.pose is None) == (b.pose is None) and (a.covariance is None) == (b.covariance is None)
    if a.pose is not None:
        assert np.allclose(a.pose.C, b.pose.C, atol=1e-12) and np.allclose(
            a.pose.t, b.pose.t, atol=1e-10
        )
    for f in ("cost", "dual_cost", "radius_pos_m", "radius_rot_deg"):
        assert getattr(a, f) == pytest.approx(getattr(b, f), rel=1e-8, abs=1e-13, nan_ok=True), f
    assert a.rdg == pytest.approx(b.rdg, abs=1e-9, nan_ok=True)  # rdg_max 1e-5; eigh vs eigvalsh
    assert a.svr == b.svr or (np.isnan(a.svr) and np.isnan(b.svr))
    if a.covariance is not None:
        assert np.allclose(a.covariance, b.covariance, rtol=1e-8, atol=1e-14)


def _general(config=None):
    est = WahbaEstimator(config or EstimatorConfig())
    est._step.has_frame = False  # the certifier's frame source computes the frame candidates
    return est


def _spy(monkeypatch):
    """Counts of the compiled step's own certificates: decided (published from its packed
    result) and handed back (the Python side refused it: the general route decided)."""
    from autotight_ros.estimators.wahba import _WahbaAdapter

    counts = {"decided": 0, "handed_back": 0}
    real = _WahbaAdapter._step_certificate

    def spy(self, *args):
        cert = real(self, *args)
        counts["decided" if cert is not None else "handed_back"] += 1
        return cert

    monkeypatch.setattr(_WahbaAdapter, "_step_certificate", spy)
    return counts


def test_compiled_frame_candidates_give_the_frame_sources_estimate(monkeypatch):
    """The local step's compiled frame candidates (kernels/wahba_fused.py) judged by the
    certifier against the certifier's own frame source on the same data: identical decisions and
    reasons, numbers to round-off; the compiled candidates decide the certified poses."""
    counts = _spy(monkeypatch)
    one, general = WahbaEstimator(EstimatorConfig()), _general()
    assert one._step is not None and one._step.has_frame
    n = 0
    for meas in _fused_problems():
        a, b = one.estimate(meas), general.estimate(meas)
        _same_estimate(a, b)
        n += 1
    assert counts["decided"] > 20 and n - counts["decided"] > 3, counts
    # invalid inputs never reach the kernel (validation is shared)
    meas = _fused_problems()[0]
    bad = WahbaEstimator(EstimatorConfig()).estimate(
        type(meas)(meas.landmarks, meas.points, -meas.weights)
    )
    assert bad.status == "invalid_input"


def test_compiled_candidates_withdraw_like_the_frame_source():
    """Tight radius / rotation-std thresholds: the compiled candidates are rejected exactly where
    the frame source's are (radius: then the SDP fallback; rotation std: withdrawn)."""
    from dataclasses import replace

    from autotight_ros.sdp.settings import TightnessThresholds

    meas = _fused_problems()[21]
    for thr in (
        TightnessThresholds(radius_pos_max_m=1e-9),
        TightnessThresholds(max_rotation_std_deg=1e-6),
    ):
        cfg = replace(EstimatorConfig(), thresholds=thr)
        a, b = WahbaEstimator(cfg).estimate(meas), _general(cfg).estimate(meas)
        assert not a.certified
        _same_estimate(a, b)


def test_the_judge_decides_what_the_kernel_stop_hint_accepts(monkeypatch):
    """A compiled verdict that accepts too much (rdg_max 1 inside the kernel) must not
    certify: the judge's rule asked again on the packed row (with the estimator's thresholds)
    refuses, and the general route decides from its start."""
    from autotight_ros.kernels import wahba_fused as kf

    counts = _spy(monkeypatch)
    est, general = WahbaEstimator(EstimatorConfig()), _general()
    est._step.params[kf.P_RDG_MAX] = 1.0
    est._step.params[kf.P_EPS_MAX] = 1e9
    for meas in _fused_problems():
        a, b = est.estimate(meas), general.estimate(meas)
        _same_estimate(a, b)
    assert counts["handed_back"] > 0, counts


def test_an_initial_pose_takes_the_same_route():
    """With an initial pose the compiled step starts Newton there (as the Python conditioning
    would: t in conditioned units before the shift): the start near the truth certifies."""
    rng = np.random.default_rng(3)
    est = WahbaEstimator(EstimatorConfig())
    for n in (6, 30):
        truth, meas = simulate_stereo(rng, noise=0.5, n_landmarks=n)
        a, b = est.estimate(meas, init=truth), _general().estimate(meas, init=truth)
        _same_estimate(a, b)
        assert a.certified


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # overflow of the 1.7e308 inputs
def test_validation_sum_comes_with_the_terms_and_stops_before_lapack():
    """kernels.wahba_terms.validated_terms: the entry sum first (non-finite: no LAPACK call on
    it, the caller reports the bad value); finite data whose sum overflows still validates."""
    from autotight_ros.kernels import wahba_terms as kw

    meas = _instances(1, sizes=(8,))[0]
    m, p, W = (np.asarray(a, dtype=float) for a in (meas.landmarks, meas.points, meas.weights))
    total, pd, Ws, mbar, mc, ev = kw.validated_terms(m, p, W)
    assert total == pytest.approx(m.sum() + p.sum() + W.sum(), rel=1e-12)
    ref = kw.checked_terms(m, p, W)
    assert pd == ref[0] and np.array_equal(Ws, ref[1]) and np.array_equal(ev, ref[4])
    bad = p.copy()
    bad[3, 1] = np.nan
    assert not np.isfinite(kw.validated_terms(m, bad, W)[0])
    est = WahbaEstimator(EstimatorConfig())
    assert "non-finite" in est.estimate(type(meas)(m, bad, W)).reason
    huge = p.copy()
    huge[0, 0], huge[1, 0] = 1.7e308, 1.7e308  # finite entries, the sum overflows
    e = est.estimate(type(meas)(m, huge, W))
    assert "non-finite" not in e.reason and e.status != "certified"


def test_a_kernel_cache_entry_is_stamped_with_the_kernels_it_calls():
    """The fused SDP call compiles the IPM and the small Cholesky helpers into its own machine
    code: its cache stamp carries their SHA-256 (computed here independently), so editing
    kernels/sdp_ipm.py or kernels/small.py recompiles it instead of loading stale code."""
    import hashlib
    from pathlib import Path

    from autotight_ros.kernels import sdp_post
    from autotight_ros.kernels.backend import kernel_dependencies

    deps = kernel_dependencies(sdp_post.__file__)
    folder = Path(sdp_post.__file__).parent
    for name in ("sdp_ipm", "small"):
        assert deps[name] == hashlib.sha256((folder / f"{name}.py").read_bytes()).hexdigest()
    assert "sdp_post" not in deps and "wahba_fused" not in deps
