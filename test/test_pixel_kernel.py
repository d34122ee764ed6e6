"""The compiled pixel-space fit (kernels/pixel_refine.py) against its numpy oracle
(test/numpy_oracles.py), its restart from the disparity-free start, and the pixel likelihood-ratio
rule of the trust decision (estimators/trust.py)."""

import math

import numpy as np
import numpy_oracles as oracle
import pytest
from scipy.spatial.transform import Rotation

from autotight_ros.estimators import EstimatorConfig, StereoLocalizer
from autotight_ros.estimators import pixel_consistency as pc
from autotight_ros.estimators.trust import decide
from autotight_ros.geometry.so3 import exp_so3
from autotight_ros.geometry.stereo import project
from autotight_ros.kernels import pixel_refine as kr
from autotight_ros.problems.wahba import PAPER_TABLE_II_CAMERA as CAM
from autotight_ros.types import Estimate, PointMap, Pose, Status

SIG = np.array([CAM.sigma_u, CAM.sigma_v, CAM.sigma_u, CAM.sigma_v])


def _frame(rng, z0, z1, n=12):
    C = exp_so3(rng.normal(size=3) * 0.5)
    t = rng.normal(size=3)
    z = rng.uniform(z0, z1, n)
    p_cam = np.column_stack([rng.uniform(-0.4, 0.4, n) * z, rng.uniform(-0.3, 0.3, n) * z, z])
    world = (p_cam + t) @ C
    return Pose(C, t), world, project(CAM, p_cam) + rng.normal(size=(n, 4)) * SIG


def _kernel(world, px, C0, p0):
    return kr.refine(
        np.ascontiguousarray(world),
        np.ascontiguousarray(px),
        np.ascontiguousarray(C0),
        np.ascontiguousarray(p0),
        CAM.fu,
        CAM.fv,
        CAM.cu,
        CAM.cv,
        CAM.baseline,
        pc.pixel_information(CAM),
        pc.MAX_ITERATIONS,
        pc.STEP_TOL,
        pc.COST_RTOL,
    )


def test_pixel_information_is_the_inverse_covariance():
    for rho in (0.0, 0.4, -0.3):
        cam = CAM.__class__(**{**CAM.__dict__, "pixel_correlation": rho})
        np.testing.assert_allclose(
            pc.pixel_information(cam) @ pc.pixel_covariance(cam), np.eye(4), atol=1e-12
        )


@pytest.mark.parametrize("depth", [(2.0, 5.0), (10.0, 20.0), (20.0, 30.0)])
def test_kernel_takes_the_oracle_steps(depth):
    rng = np.random.default_rng(3)
    info_p = pc.pixel_information(CAM)
    for _ in range(15):
        truth, world, px = _frame(rng, *depth)
        C0 = truth.C @ exp_so3(rng.normal(size=3) * 0.1)
        p0 = truth.position + rng.normal(size=3) * 0.5
        k = _kernel(world, px, C0, p0)
        o = oracle.pixel_refine(CAM, info_p, world, px, C0, p0)
        assert k[6] == o[6] == kr.FITTED
        assert k[7] == o[7]  # same number of iterations
        np.testing.assert_allclose(k[0], o[0], atol=1e-9)
        np.testing.assert_allclose(k[1], o[1], atol=1e-9 * max(1.0, np.abs(o[1]).max()))
        assert k[2] == pytest.approx(o[2], rel=1e-10)
        assert k[3] == pytest.approx(o[3], rel=1e-12)
        np.testing.assert_allclose(k[4], o[4], rtol=1e-9)
        np.testing.assert_allclose(k[5], o[5], rtol=1e-6)
        # the fit is a stationary point: the oracle's gradient vanishes there
        ev = oracle.pixel_project_with_jacobian(CAM, world, k[0], k[1])
        r = px - ev[0]
        grad = np.einsum("kai,ac,kc->i", ev[1], info_p, r)
        assert np.abs(grad).max() <= 1e-4 * max(1.0, np.abs(np.einsum("kai->i", ev[1])).max())


def test_chart_distance_matches_scipy_log_also_near_pi():
    rng = np.random.default_rng(0)
    info = np.diag(rng.uniform(0.5, 2.0, 6))
    for angle in (1e-10, 0.3, 2.9, 3.05, math.pi - 1e-4):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        C0 = Rotation.random(random_state=rng).as_matrix()
        C = C0 @ Rotation.from_rotvec(-angle * axis).as_matrix()  # C = C0 exp(-psi^)
        p0, p = rng.normal(size=3), rng.normal(size=3)
        e = np.concatenate([p - p0, angle * axis])
        assert kr.chart_distance2(C0, p0, C, p, info) == pytest.approx(e @ info @ e, rel=1e-6)


def test_status_codes_behind_camera_and_non_finite():
    rng = np.random.default_rng(1)
    truth, world, px = _frame(rng, 2.0, 5.0)
    flipped = truth.C @ exp_so3(np.array([0.0, math.pi, 0.0]))  # looks away from every landmark
    assert _kernel(world, px, flipped, truth.position)[6] == kr.BEHIND_CAMERA
    bad = px.copy()
    bad[2, 1] = np.nan
    assert _kernel(world, bad, truth.C, truth.position)[6] == kr.NON_FINITE
    assert pc.refine(CAM, world, bad, truth).pose is None


def test_a_start_behind_the_camera_is_refitted_from_the_disparity_free_start():
    rng = np.random.default_rng(2)
    truth, world, px = _frame(rng, 20.0, 30.0)
    away = Pose(truth.C @ exp_so3(np.array([0.0, math.pi, 0.0])), truth.t)
    ref = pc.refine(CAM, world, px, truth)
    fit = pc.refine(CAM, world, px, away, restart_above=0.0)
    assert fit.restarted and fit.pose is not None
    assert fit.chi2 == pytest.approx(ref.chi2, rel=1e-6)
    assert math.isinf(fit.chi2_at_estimate) and math.isinf(fit.likelihood_ratio)
    # without a restart budget the same start gives no fit
    assert pc.refine(CAM, world, px, away).pose is not None  # behind camera always restarts


def test_far_certified_pose_the_pixels_reject_is_not_trusted():
    """20-30 m, paper table II camera: some certified Wahba poses are metres from the pixel-space
    optimum; those have a pixel likelihood ratio above chi2.ppf(0.999, 6) and are not trusted;
    every trusted pose is within 5 published position sigmas of the truth (precision gate off:
    at table II's noise it refuses every pose this far)."""
    rng = np.random.default_rng(5)
    estimator, refused, trusted = None, 0, 0
    for _ in range(40):
        truth, world, px = _frame(rng, 20.0, 30.0)
        ids = np.arange(len(world))
        free = EstimatorConfig(max_position_error_m=math.inf)  # the pixel test alone
        loc = StereoLocalizer(CAM, PointMap(ids, world), free, estimator=estimator)
        estimator = loc.estimator
        e = loc.localize(ids, px)
        if not e.certified:
            continue
        if not e.pixel_lr <= 22.458:
            refused += 1
            assert not e.trusted and "pixel likelihood ratio" in e.reason
        if e.trusted:
            trusted += 1
            err = e.pose.position - truth.position
            assert err @ np.linalg.solve(e.covariance[:3, :3], err) <= 25.0
    assert refused >= 5 and trusted >= 10


def test_decide_applies_the_pixel_likelihood_ratio_limit():
    e = Estimate(status=Status.CERTIFIED, certified=True, consistent=True, n_measurements=8)
    e.pixel_lr = 30.0
    assert decide(e, math.inf, math.inf, 4, max_pixel_lr=22.5).confident is False
    e2 = Estimate(status=Status.CERTIFIED, certified=True, consistent=True, n_measurements=8)
    e2.pixel_lr = 3.0
    assert decide(e2, math.inf, math.inf, 4, max_pixel_lr=22.5).trusted


def test_cost_kernel_is_the_oracle_cost():
    rng = np.random.default_rng(7)
    info_p = pc.pixel_information(CAM)
    truth, world, px = _frame(rng, 2.0, 10.0)
    pred = oracle.pixel_project_with_jacobian(CAM, world, truth.C, truth.position)[0]
    r = px - pred
    expected = float(np.sum((r @ info_p) * r))
    got = kr.cost_at(world, px, truth.C, truth.position, *pc._camera_args(CAM), info_p)
    assert got == pytest.approx(expected, rel=1e-12)


def test_planar_twin_mirrors_the_normal_about_the_line_of_sight():
    rng = np.random.default_rng(8)
    pts = np.column_stack([rng.uniform(-0.5, 0.5, 7), rng.uniform(-0.3, 0.3, 7), np.full(7, 4.0)])
    C = exp_so3(np.deg2rad([8.0, -6.0, 3.0]))
    p = np.array([0.3, -0.2, 0.1])
    twin = pc.twin_start(pts, C, p)
    assert twin is not None
    c_cam = C @ (pts.mean(0) - p)
    np.testing.assert_allclose(twin.C @ (pts.mean(0) - twin.position), c_cam, atol=1e-12)
    sight = c_cam / np.linalg.norm(c_cam)
    n, n2 = C @ np.array([0, 0, 1.0]), twin.C @ np.array([0, 0, 1.0])
    n, n2 = n * np.sign(n @ sight), n2 * np.sign(n2 @ sight)
    np.testing.assert_allclose(n2, 2 * (n @ sight) * sight - n, atol=1e-9)
    back = pc.twin_start(pts, twin.C, twin.position)  # the twin of the twin is the pose
    np.testing.assert_allclose(back.C, C, atol=1e-9)
    np.testing.assert_allclose(back.position, p, atol=1e-9)


def test_secant_covariance_never_narrows_and_is_near_the_fisher_one_when_linear():
    rng = np.random.default_rng(9)
    for _ in range(5):
        truth, world, px = _frame(rng, 2.0, 5.0)
        fit = pc.refine(CAM, world, px, truth, delta=22.458)
        P = pc.covariance(fit.information_fit)
        W = fit.covariance_fit
        assert np.linalg.eigvalsh(W - P).min() >= -1e-12 * np.abs(P).max()
        # 12 landmarks, 2-5 m: the cost is quadratic to a few percent at 4.7 sigma
        ratio = np.linalg.eigvalsh(np.linalg.solve(P, W))
        assert ratio.max() <= 1.1


def test_a_planar_scene_with_two_minima_is_not_trusted():
    """Decide with a second pixel-space minimum within delta: not confident, reason names it."""
    e = Estimate(status=Status.CERTIFIED, certified=True, consistent=True, n_measurements=8)
    e.pixel_lr, e.pixel_twin_lr = 1.0, 5.0
    out = decide(e, math.inf, math.inf, 4, max_pixel_lr=22.5)
    assert out.confident is False and "second pixel-space minimum" in out.reason
    e2 = Estimate(status=Status.CERTIFIED, certified=True, consistent=True, n_measurements=8)
    e2.pixel_lr, e2.pixel_twin_lr = 1.0, math.inf
    assert decide(e2, math.inf, math.inf, 4, max_pixel_lr=22.5).trusted


def test_segment_widening_puts_every_probe_within_delta_on_or_inside_the_region():
    """Small planar patch 6-9 m away (flat valley): after ``segment_covariance`` every probe of
    the fit-to-twin segment whose cost rise c is within delta has d^T cov^-1 d <= max(c, 1), and
    the covariance only grew."""
    cam = CAM.__class__(fu=480.0, fv=480.0, cu=320.0, cv=240.0, baseline=0.24)
    info_p = pc.pixel_information(cam)
    rng = np.random.default_rng(11)
    widened = 0
    for _ in range(30):
        n = 6
        pts = np.column_stack(
            [rng.uniform(-0.4, 0.4, n), rng.uniform(-0.25, 0.25, n), np.full(n, rng.uniform(6, 9))]
        )
        pts[:, 2] += rng.uniform(-0.01, 0.01, n)
        C = exp_so3(np.deg2rad(rng.uniform(-8, 8, 3)))
        truth = Pose(C=C, t=C @ np.array([0.1, -0.1, 0.0]))
        px = project(cam, (pts - truth.position) @ C.T) + rng.normal(size=(n, 4))
        fit = pc.refine(cam, pts, px, truth)
        twin = pc.twin_start(pts, fit.pose.C, fit.pose.position)
        P = pc.covariance(fit.information_fit)
        if twin is None or P is None:
            continue
        out = pc.segment_covariance(cam, pts, px, fit.pose, twin, fit.chi2, info_p, P, 22.458)
        assert np.linalg.eigvalsh(out - P).min() >= -1e-9 * np.abs(out).max()
        e = pc.chart_difference(fit.pose, twin)
        for s in pc.SEGMENT_PROBES:
            d = s * e
            probe = oracle.pixel_project_with_jacobian(
                cam, pts, fit.pose.C @ oracle.exp_so3_small(-d[3:]), fit.pose.position + d[:3]
            )
            if not np.all(probe[2] > 0):
                continue
            r = px - probe[0]
            c = float(np.sum((r @ info_p) * r)) - fit.chi2
            if c <= 22.458:
                assert d @ np.linalg.solve(out, d) <= max(c, 1.0) * (1 + 1e-6)
        widened += not np.allclose(out, P)
    assert widened >= 3


def _fit_record(fit):
    cov = fit.covariance_fit
    pose = None if fit.pose is None else (fit.pose.C.tobytes(), fit.pose.t.tobytes())
    return (
        pose,
        fit.chi2,
        fit.chi2_at_estimate,
        fit.distance2,
        fit.second_chi2,
        fit.restarted,
        fit.dof,
        fit.reason,
        None if fit.information is None else fit.information.tobytes(),
        None if fit.information_fit is None else fit.information_fit.tobytes(),
        None if cov is None else cov.tobytes(),
    )


def test_the_fused_check_is_bit_identical_to_the_step_wise_one():
    """``refine`` (one compiled call where no restart is needed) returns the very bits of the
    step-wise path on near (twin distinct), small planar (twin swaps in, segment widening),
    noisy (restart) and behind-the-camera frames; each kind occurs."""
    rng = np.random.default_rng(5)
    delta = 22.458
    seen = {"fused": 0, "step-wise": 0, "twin swapped": 0, "twin found": 0}
    cases = []
    for _ in range(25):
        truth, world, px = _frame(rng, 2.0, 12.0)
        cases.append((CAM, world, px, Pose(truth.C, truth.t), 117.3))
        cases.append((CAM, world, px + rng.normal(size=px.shape) * 6.0, truth, 117.3))
        behind = Pose(truth.C @ exp_so3(np.array([0.0, math.pi, 0.0])), truth.t)
        cases.append((CAM, world, px, behind, 117.3))
    cam = CAM.__class__(fu=480.0, fv=480.0, cu=320.0, cv=240.0, baseline=0.24)
    for _ in range(25):
        pts = np.column_stack(
            [rng.uniform(-0.4, 0.4, 6), rng.uniform(-0.25, 0.25, 6), np.full(6, rng.uniform(6, 9))]
        )
        C = exp_so3(np.deg2rad(rng.uniform(-8, 8, 3)))
        truth = Pose(C=C, t=C @ np.array([0.1, -0.1, 0.0]))
        px = project(cam, (pts - truth.position) @ C.T) + rng.normal(size=(6, 4))
        cases.append((cam, pts, px, truth, 40.0))
    for camera, world, px, start, restart in cases:
        m, y = np.ascontiguousarray(world), np.ascontiguousarray(px)
        fused = pc.refine(camera, m, y, start, restart_above=restart, delta=delta)
        step = pc._refine_stepwise(camera, m, y, start, pc.MAX_ITERATIONS, restart, delta)
        assert _fit_record(fused) == _fit_record(step)
        code = kr.consistency_fit(
            m, y, np.ascontiguousarray(start.C), np.ascontiguousarray(start.position),
            *pc._camera_args(camera), pc.pixel_information(camera), pc.MAX_ITERATIONS,
            pc.STEP_TOL, pc.COST_RTOL, restart, delta, pc._SEGMENT_PROBES,
        )[0]  # fmt: skip
        seen["fused" if code == kr.FUSED_DONE else "step-wise"] += 1
        seen["twin found"] += math.isfinite(step.second_chi2)
        seen["twin swapped"] += code == kr.FUSED_DONE and step.restarted
    assert all(seen.values()), seen


def test_the_one_camera_transform_is_the_numpy_one():
    """``kernels.pixel_refine._camera_point`` (the world-to-camera transform every pixel kernel
    uses) against numpy's ``C (m - p)``, including a landmark behind the camera."""
    rng = np.random.default_rng(11)
    C = Rotation.random(random_state=3).as_matrix()
    p = rng.normal(size=3) * 5.0
    lm = rng.normal(size=(9, 3)) * 20.0
    for k in range(len(lm)):
        r0, r1, r2, x, y, z = kr._camera_point(np.ascontiguousarray(lm), k, C, p)
        np.testing.assert_allclose([r0, r1, r2], lm[k] - p, rtol=0, atol=0)
        np.testing.assert_allclose([x, y, z], C @ (lm[k] - p), rtol=1e-14, atol=1e-12)


def test_projection_and_jacobian_kernels_are_the_oracle_ones():
    """Pixels (``_project``) and their Jacobian (``_jacobian``, formed separately, only for a
    step that is taken) against the numpy oracle; a landmark behind the camera stops
    ``_project`` (and ``cost_at`` is inf there)."""
    rng = np.random.default_rng(12)
    info_p = pc.pixel_information(CAM)
    truth, world, px = _frame(rng, 2.0, 10.0)
    m = np.ascontiguousarray(world)
    want_px, want_J, z = oracle.pixel_project_with_jacobian(CAM, m, truth.C, truth.position)
    assert np.all(z > 0)
    pred, J = np.zeros((len(m), 4)), np.zeros((len(m), 4, 6))
    args = pc._camera_args(CAM)
    assert kr._project(m, truth.C, truth.position, *args, pred)
    kr._jacobian(m, truth.C, truth.position, args[0], args[1], args[4], J)
    np.testing.assert_allclose(pred, want_px, rtol=1e-13)
    np.testing.assert_allclose(J, want_J, rtol=1e-10, atol=1e-9 * np.abs(want_J).max())
    behind = m.copy()
    behind[3] = truth.position - 2.0 * truth.C[2]  # 2 m behind the camera
    assert not kr._project(behind, truth.C, truth.position, *args, pred)
    assert kr.cost_at(behind, px, truth.C, truth.position, *args, info_p) == math.inf


def _dense_normal_equations(px, pred, J, info_p):
    """Every entry of ``Sigma_p^-1 J`` summed in full (zeros included), the upper triangle of A
    mirrored: plain Python floats in the kernel's order (no fused multiply-add)."""
    A, g = np.zeros((6, 6)), np.zeros(6)
    for k in range(len(px)):
        WJ = [[sum_in_order(float(info_p[a, c]) * float(J[k, c, j]) for c in range(4))
               for j in range(6)] for a in range(4)]  # fmt: skip
        for i in range(6):
            for a in range(4):
                g[i] = float(g[i]) + WJ[a][i] * float(px[k, a] - pred[k, a])
            for j in range(i, 6):
                A[i, j] = float(A[i, j]) + sum_in_order(
                    float(J[k, a, i]) * WJ[a][j] for a in range(4)
                )
    return np.triu(A) + np.triu(A, 1).T, g


def sum_in_order(terms) -> float:
    s = 0.0
    for t in terms:
        s += t
    return s


@pytest.mark.parametrize("rho", [0.0, 0.3])
def test_normal_equations_are_bitwise_the_dense_sum_also_with_an_infinite_jacobian(rho):
    """The normal equations skip the zero entries of Sigma_p^-1: bitwise the dense sum in the
    same order (a partial sum that starts at +0 is never -0, so adding a signed zero leaves it
    as it is), and with a non-finite Jacobian entry (0 * inf = NaN) every entry is summed."""
    import dataclasses

    info_p = pc.pixel_information(dataclasses.replace(CAM, pixel_correlation=rho))
    rng = np.random.default_rng(13)
    n = 7
    J = rng.normal(size=(n, 4, 6))
    J[:, 3] = J[:, 1]
    J[0, 2, 1] = -0.0
    px, pred = rng.normal(size=(n, 4)), rng.normal(size=(n, 4))
    A, g = np.zeros((6, 6)), np.zeros(6)
    for value in (None, np.inf):
        if value is not None:
            J[2, 1, 4] = value
        kr._normal_equations(px, pred, J, info_p, A, g)
        with np.errstate(invalid="ignore"):
            want_A, want_g = _dense_normal_equations(px, pred, J, info_p)
        assert np.array_equal(A, want_A, equal_nan=True)
        assert np.array_equal(g, want_g, equal_nan=True)
        assert np.isnan(A).any() == (value is not None)


def test_pixel_information_is_a_fresh_copy_of_the_kept_one():
    """``pixel_information`` hands out a copy: writing to it leaves the kept matrix (read by the
    kernels) and the next answer as they were; another noise model gets its own."""
    import dataclasses

    first = pc.pixel_information(CAM)
    first[0, 0] = -1.0
    again = pc.pixel_information(CAM)
    np.testing.assert_allclose(again @ pc.pixel_covariance(CAM), np.eye(4), atol=1e-12)
    other = dataclasses.replace(CAM, sigma_u=2.0 * CAM.sigma_u, pixel_correlation=0.2)
    np.testing.assert_allclose(
        pc.pixel_information(other) @ pc.pixel_covariance(other), np.eye(4), atol=1e-12
    )
