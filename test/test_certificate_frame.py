"""Rotation-frame candidates of the certificate (problems/wahba_frame.py RotationFrame).

The frame only proposes multipliers; these tests check that it is detected exactly where its
assumptions hold, that its multipliers solve the same linear system as the general path's, and
that on instances with and without local minima it certifies no pose the general path rejects.
"""

import numpy as np
import numpy_oracles as oracle
import pytest

from autotight_ros.estimators import EstimatorConfig, WahbaEstimator
from autotight_ros.estimators.wahba import _Checked, _Conditioned, _WahbaAdapter
from autotight_ros.geometry.so3 import random_rotation
from autotight_ros.local.q_solvers import gauss_newton_wahba_q
from autotight_ros.problems.range_only import RangeOnlyLifter
from autotight_ros.problems.wahba import WahbaLifter, simulate_stereo
from autotight_ros.problems.wahba_frame import RotationFrame
from autotight_ros.sdp import Certifier
from autotight_ros.sdp.conditioning import as_dense, q_scale_of
from autotight_ros.types import Pose

LIFTER = WahbaLifter()
A0 = LIFTER.get_A0()
AS = LIFTER.get_A_primary() + LIFTER.analytic_redundant_constraints(independent=True)


def _problem(seed, n=20, noise=1.0):
    gt, meas = simulate_stereo(np.random.default_rng(seed), noise=noise, n_landmarks=n)
    est = WahbaEstimator(EstimatorConfig())
    prob = _WahbaAdapter(est.lifter, _Conditioned(meas, _Checked(meas, 4), shift="initial"))
    return est, prob, gt


def test_frame_detected_only_where_its_assumptions_hold():
    assert Certifier(A0, AS, frame=RotationFrame.detect)._frame is not None
    assert Certifier(A0, AS)._frame is None  # no frame unless passed
    assert WahbaEstimator(EstimatorConfig())._core.certifier._frame is not None  # learned set
    rng = np.random.default_rng(0)
    sym = rng.normal(size=(13, 13))
    sym = sym + sym.T
    touches_t = np.zeros((13, 13))
    touches_t[9, 0] = touches_t[0, 9] = 1.0  # a constraint on t: layout broken
    in_c = np.zeros((13, 13))
    in_c[:9, :9] = sym[:9, :9]  # span no longer rotation invariant
    in_c[12, 12] = -float(np.eye(3).reshape(9) @ in_c[:9, :9] @ np.eye(3).reshape(9))  # x0 feasible
    assert Certifier(A0, AS + [touches_t], frame=RotationFrame.detect)._frame is None
    assert Certifier(A0, AS + [in_c], frame=RotationFrame.detect)._frame is None
    ro = RangeOnlyLifter(n_positions=1, lifting="z", d=3)
    assert Certifier(ro.get_A0(), ro.get_A_primary(), frame=RotationFrame.detect)._frame is None


@pytest.mark.parametrize("seed", range(3))
def test_frame_multipliers_solve_the_same_system(seed):
    _, meas = simulate_stereo(np.random.default_rng(seed), noise=1.0, n_landmarks=20)
    est = WahbaEstimator(EstimatorConfig())
    prob = _WahbaAdapter(est.lifter, None, _Checked(meas, 4), est._step)
    cert = est._core.certifier
    x = prob.local_step(None).x
    Q = as_dense(prob.Q)
    Qn = Q / q_scale_of(Q)
    m = len(cert.constraints.mats)
    MX = (cert._mats_rows @ x).reshape(m, len(x))
    _, y0c, R = oracle.frame_search(cert._frame, Qn, x)
    y0 = oracle.frame_to_original(cert._frame, y0c, R)
    y_ls = np.linalg.lstsq(MX.T, -(Qn @ x), rcond=None)[0]
    res_ls = np.abs(MX.T @ y_ls + Qn @ x).max()
    assert np.abs(MX.T @ y0 + Qn @ x).max() <= 10 * res_ls + 1e-12
    # canonical family directions map onto the family at x: H x unchanged
    for dz in (cert._frame.N0[:, j] for j in range(cert._frame.N0.shape[1])):
        assert np.abs(MX.T @ oracle.frame_to_original(cert._frame, dz, R)).max() < 1e-12
    # the frame multipliers reproduce the rotated certificate matrix exactly (span invariance)
    Ml = np.tensordot(y0c, cert.constraints.mats, axes=1)
    back = np.tensordot(y0, cert.constraints.mats, axes=1)
    assert np.allclose(back, R @ Ml @ R.T, atol=1e-12 * np.abs(Ml).max())


@pytest.mark.parametrize("seed,n", [(1, 20), (2, 20), (3, 8), (4, 6), (5, 6), (6, 50)])
def test_frame_certifies_nothing_the_general_path_rejects(seed, n):
    """Global and local minima (random starts) of one instance, certified with and without the
    frame: a frame certificate implies a general one, and every bound is <= the best cost."""
    est, prob, _ = _problem(seed + 60, n=n, noise=1.0 if n > 6 else 0.5)
    cert = est._core.certifier
    slow = Certifier(A0, AS)  # general path only (no frame)
    fast = Certifier(A0, AS, frame=RotationFrame.detect)
    rng = np.random.default_rng(seed)
    cands = []
    for k in range(12):
        C0 = random_rotation(rng) if k else np.eye(3)
        C, t, f, _, _ = gauss_newton_wahba_q(prob.Q, C0, rng.normal(size=3))
        cands.append((f, prob.lift(Pose(C=C, t=t))))
    best = min(f for f, _ in cands)
    B = 4.0 + 1e4
    for f, x in cands:
        for c in (cert, fast):
            a = c.certify(prob.Q, x, B, use_sdp=False)
            b = slow.certify(prob.Q, x, B, use_sdp=False)
            if a.certified:
                assert b.certified
            if b.certified:
                assert a.certified
            assert a.dual_cost <= best * (1 + 1e-6) + 1e-9
            if f > best * (1 + 1e-3) + 1e-9:
                assert not a.certified
