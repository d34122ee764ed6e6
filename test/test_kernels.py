"""Compiled kernels (autotight_ros/kernels) against the numpy code they replace, and the
estimators' decisions under AUTOTIGHT_BACKEND=numba against =numpy (issue 13)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from autotight_ros.estimators import EstimatorConfig, WahbaEstimator
from autotight_ros.estimators.wahba import _Checked, _Conditioned, _WahbaAdapter
from autotight_ros.kernels import COMPILED
from autotight_ros.local import q_solvers
from autotight_ros.local.wahba_gn import _procrustes, scalar_weights
from autotight_ros.problems.wahba import simulate_stereo, wahba_cost_matrix
from autotight_ros.sdp.conditioning import q_scale_of
from autotight_ros.sdp.covariance import fim_covariance
from autotight_ros.sdp.multiplier_search import Z_RADIUS, FamilySearch

pytestmark = pytest.mark.skipif(not COMPILED, reason="numba backend not active")
ROOT = Path(__file__).resolve().parent.parent


def _instances(count=6, sizes=(5, 20, 100)):
    rng = np.random.default_rng(7)
    return [simulate_stereo(rng, noise=1.0, n_landmarks=n)[1] for n in sizes for _ in range(count)]


def test_newton_kernel_follows_the_numpy_iteration():
    for meas in _instances():
        cond = _Conditioned(meas, _Checked(meas, 4), shift="initial")
        for start in cond.initial_poses:
            C1, t1, f1, it1, ok1 = q_solvers.gauss_newton_wahba_q_numpy(cond.Q, start.C, start.t)
            C2, t2, f2, it2, ok2 = q_solvers.gauss_newton_wahba_q(cond.Q, start.C, start.t)
            assert (it1, ok1) == (it2, ok2)
            assert np.allclose(C1, C2, atol=1e-12) and np.allclose(t1, t2, atol=1e-12)
            assert f2 == pytest.approx(f1, rel=1e-12, abs=1e-14)


def test_cost_matrix_closed_form_and_validation_kernels_match_numpy():
    from autotight_ros.kernels import wahba_terms as kw
    for meas in _instances(3):
        m, p, W = meas.landmarks, meas.points, meas.weights
        Q = wahba_cost_matrix(m, p, W)
        assert np.allclose(kw.wahba_cost_matrix(m, p, W), Q, rtol=1e-13, atol=1e-12 * abs(Q).max())
        w = scalar_weights(W)
        ref = _procrustes(m, p, w / w.sum())
        status, C, t = kw.closed_form(m, p, W)
        assert status == 0 and np.allclose(C, ref.C, atol=1e-12) and np.allclose(t, ref.t)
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
        L = cond.chart_jacobian(pose)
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
        ad = _WahbaAdapter(est.lifter, _Conditioned(meas, _Checked(meas, 4), shift="initial"))
        x = ad.lift(ad.local_solve(None))
        Qn = ad.Q / q_scale_of(ad.Q)
        S0_ref, y0c, R = fr.search(Qn, x)
        search = FamilySearch.from_compressed(S0_ref, fr.N0, fr.Sk_rows)
        expected = [fr.to_original(y0c + dz, R) for dz in search.candidates(3)]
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


def _decisions(backend: str) -> dict:
    env = {**os.environ, "AUTOTIGHT_BACKEND": backend, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, str(ROOT / "test" / "backend_decisions.py")], env=env,
                         check=True, capture_output=True, text=True, timeout=600).stdout
    return json.loads(out)


def test_compiled_and_numpy_backends_take_the_same_decisions():
    ref, got = _decisions("numpy"), _decisions("numba")
    assert (ref["backend"], got["backend"]) == ("numpy", "numba")
    assert len(ref["rows"]) == len(got["rows"]) > 100
    statuses = {r["status"] for r in ref["rows"]}
    assert {"certified", "invalid_input"} <= statuses  # the set exercises accept and reject
    assert any(r["status"] == "not_certified" or "sdp_fallback" in r["method"] for r in ref["rows"])
    for a, b in zip(ref["rows"], got["rows"]):
        assert (a["status"], a["certified"], a["method"]) == (b["status"], b["certified"],
                                                               b["method"]), (a, b)
        if a["t"] is not None:
            assert np.allclose(a["t"], b["t"], atol=1e-6)


def test_an_unknown_backend_is_an_error():
    env = {**os.environ, "AUTOTIGHT_BACKEND": "fortran", "PYTHONPATH": str(ROOT)}
    res = subprocess.run([sys.executable, "-c", "import autotight_ros.kernels"], env=env,
                         capture_output=True, text=True, timeout=120)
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
                a = q_solvers.levenberg_marquardt_range_q_numpy(ad.Q, start)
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
