"""Trust = certified, consistency tested and passed, confident (estimators/trust.py): the
untestable case, the SVR non-gate, the rectification test and a first-principles test of the
confidence radius."""

import math

import numpy as np
import pytest

from autotight_ros.estimators import EstimatorConfig, RangeLocalizer, StereoLocalizer, trust
from autotight_ros.geometry.so3 import exp_so3
from autotight_ros.geometry.stereo import project
from autotight_ros.problems.wahba import condition_wahba, wahba_cost_matrix
from autotight_ros.sdp import confidence, radius
from autotight_ros.sdp.settings import TightnessThresholds
from autotight_ros.types import PointMap, Pose, StereoCamera
from msg_adapters.estimates import diagnostic_status_from_estimate, diagnostic_values

CAM = StereoCamera(fu=480.0, fv=480.0, cu=320.0, cv=240.0, baseline=0.24, sigma_u=1.0, sigma_v=1.0)


def _frame(rng, n=12, sigma=1.0):
    C = exp_so3(rng.normal(size=3) * 0.5)
    t = rng.normal(size=3)
    p_cam = np.column_stack(
        [rng.uniform(-1.5, 1.5, n), rng.uniform(-1, 1, n), rng.uniform(2, 5, n)]
    )
    world = (p_cam + t) @ C
    return Pose(C=C, t=t), world, project(CAM, p_cam) + rng.normal(size=(n, 4)) * sigma


def test_range_without_sigmas_is_never_trusted():
    rng = np.random.default_rng(3)
    anchors = rng.uniform(-5, 5, size=(8, 3))
    x = rng.uniform(-2, 2, 3)
    r = np.linalg.norm(anchors - x, axis=1) + 0.5 * (np.arange(8) == 0)  # 0.5 m bias
    e = RangeLocalizer(PointMap(np.arange(8), anchors)).localize(np.arange(8), r)
    assert e.certified and e.consistent is None and not e.trusted
    assert "not testable" in e.reason and "not trusted" in e.reason
    values = diagnostic_values(diagnostic_status_from_estimate(e, "x"))
    assert values["trusted"] is False and values["consistency_tested"] is False
    assert values["gap_rel_cost"] == pytest.approx((e.cost - e.dual_cost) / abs(e.cost))
    with_sigmas = RangeLocalizer(PointMap(np.arange(8), anchors)).localize(
        np.arange(8), r - 0.5 * (np.arange(8) == 0), sigmas=np.full(8, 0.05)
    )
    assert with_sigmas.consistent is True


def test_sdp_strategy_is_not_gated_by_svr():
    rng = np.random.default_rng(4)
    _, world, pixels = _frame(rng)
    ids = np.arange(len(world))
    cfg = EstimatorConfig(strategy="sdp", thresholds=TightnessThresholds(svr_min=1e300))
    e = StereoLocalizer(CAM, PointMap(ids, world), cfg).localize(ids, pixels)
    assert e.certified and e.svr < 1e300  # certified from gap + radius alone


def test_rectification_refuses_a_pair_on_the_wrong_row():
    rng = np.random.default_rng(5)
    _, world, pixels = _frame(rng)
    ids = np.arange(len(world))
    bad = pixels.copy()
    bad[3, 3] += 40.0  # right keypoint 40 px off the left one's row
    e = StereoLocalizer(CAM, PointMap(ids, world)).localize(ids, bad)
    assert e.n_rectification_rejected == 1 and e.n_measurements == len(ids) - 1
    assert trust.RECTIFICATION_REASON in e.reason
    values = diagnostic_values(diagnostic_status_from_estimate(e, "x"))
    assert values["n_rectification_rejected"] == 1
    ok = StereoLocalizer(CAM, PointMap(ids, world)).localize(ids, pixels)
    assert ok.n_rectification_rejected == 0 and ok.trusted


def test_published_keys_and_gap_relative_to_cost():
    rng = np.random.default_rng(6)
    _, world, pixels = _frame(rng)
    ids = np.arange(len(world))
    e = StereoLocalizer(CAM, PointMap(ids, world)).localize(ids, pixels)
    values = diagnostic_values(diagnostic_status_from_estimate(e, "x"))
    assert values["gap_rel_cost"] == pytest.approx((e.cost - e.dual_cost) / abs(e.cost))
    assert values["conf_radius_pos_m"] >= values["radius_pos_m"]
    assert values["confident"] is True and values["trusted"] is True
    strict = EstimatorConfig(conf_radius_max_pos_m=1e-3, conf_radius_max_rot_deg=90.0)
    s = StereoLocalizer(CAM, PointMap(ids, world), strict).localize(ids, pixels)
    assert s.certified and s.consistent and not s.confident and not s.trusted
    assert "not confident" in s.reason


# ------------------------------------------------------------------ radius from first principles
def _wahba_cost(world, points, W, C, t):
    e = world @ C.T - t - points
    return float(np.einsum("ki,kij,kj->", e, W, e))


def _problem(seed):
    rng = np.random.default_rng(seed)
    _, world, pixels = _frame(rng)
    ids = np.arange(len(world))
    loc = StereoLocalizer(CAM, PointMap(ids, world))
    e = loc.localize(ids, pixels)
    meas = loc.measurements(ids, pixels)[0]
    assert e.certified
    cm, cond = condition_wahba(meas)
    pc = cond.to_conditioned(e.pose)
    points = cm.points + pc.t
    Q = wahba_cost_matrix(cm.landmarks, points, cm.weights)
    x = np.concatenate([pc.C.T.reshape(9), np.zeros(3), [1.0]])
    cert = trust._wahba_certifier(loc.estimator, meas)
    bound = trust._wahba_norm_bound(Q)
    return cm, points, pc, Q, x, cert, bound


def _farthest_within(cm, points, pc, f_max, rng, n_dirs=60):
    """Largest lifted distance |x - x_hat| among feasible poses of cost <= f_max found by
    bisection along random pose directions (translation and rotation mixed), computed with the
    test's own cost."""
    W = 0.5 * (cm.weights + np.swapaxes(cm.weights, 1, 2))
    best = 0.0
    for k in range(n_dirs):
        dt = rng.normal(size=3)
        dr = rng.normal(size=3) * (0.0 if k % 3 == 0 else 0.05)
        lo, hi = 0.0, 1.0
        while _wahba_cost(cm.landmarks, points, W, pc.C @ exp_so3(hi * dr), hi * dt) <= f_max:
            hi *= 2.0
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if _wahba_cost(cm.landmarks, points, W, pc.C @ exp_so3(mid * dr), mid * dt) <= f_max:
                lo = mid
            else:
                hi = mid
        C = pc.C @ exp_so3(lo * dr)
        d = np.concatenate([(C - pc.C).T.reshape(9), lo * dt])
        best = max(best, float(np.linalg.norm(d)))
    return best


@pytest.mark.parametrize("seed", [1, 2])
def test_confidence_radius_bounds_every_pose_within_delta(seed):
    cm, points, pc, Q, x, cert, bound = _problem(seed)
    delta = trust.confidence_delta(0.999, 6)
    f = float(x @ Q @ x)
    _, lifted = confidence.lifted_confidence_radius(cert, Q, x, delta, bound)
    reach = _farthest_within(cm, points, pc, f + delta, np.random.default_rng(seed))
    assert reach <= lifted
    # the block bounds hold as well
    r_c, r_t = confidence.block_confidence_radii(cert, Q, x, delta, bound, (range(9), range(9, 12)))
    assert reach <= math.hypot(r_c, r_t)
    assert reach > 0.0  # not vacuous: poses other than the estimate were reached


def test_small_frames_need_min_trusted_measurements():
    rng = np.random.default_rng(8)
    _, world, pixels = _frame(rng, n=3)
    ids = np.arange(3)
    e = StereoLocalizer(CAM, PointMap(ids, world), EstimatorConfig(min_measurements=3)).localize(
        ids, pixels
    )
    assert e.certified and e.consistent and e.confident is False and not e.trusted
    assert "min_trusted_measurements" in e.reason
    ok = StereoLocalizer(
        CAM, PointMap(ids, world), EstimatorConfig(min_measurements=3, min_trusted_measurements=3)
    ).localize(ids, pixels)
    assert ok.trusted


# --------------------------------------- range-only: a problem where the radius is nearly attained
def _range_problem(seed):
    """Tag near the centroid of 8 anchors at the corners of a cube (conditioned units), range std
    1 cm, the weighted eq 26 cost built here (x = [1, theta, |theta|^2]) and its local optimum."""
    from autotight_ros.constraints.check import checked_constraints
    from autotight_ros.constraints.factory import make_provider
    from autotight_ros.problems.range_only import RangeOnlyLifter
    from autotight_ros.sdp.certificate import Certifier

    lifter = RangeOnlyLifter(n_positions=1, lifting="z", d=3)
    cert = Certifier(
        lifter.get_A0(),
        checked_constraints(make_provider(EstimatorConfig(constraints="primary"), lifter), lifter),
    )
    rng = np.random.default_rng(seed)
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    a = corners * 0.577 + rng.normal(size=(8, 3)) * 0.05
    sig = 0.01
    d = np.linalg.norm(a - rng.normal(size=3) * 0.02, axis=1) + rng.normal(size=8) * sig
    w = 1.0 / (4.0 * sig**2 * (d**2 + sig**2))

    def cost(t):
        return float(np.sum(w * (d**2 - ((a - t) ** 2).sum(1)) ** 2))

    th = np.zeros(3)
    for _ in range(50):  # Gauss-Newton on theta
        r = d**2 - ((a - th) ** 2).sum(1)
        J = 2.0 * (a - th)
        th = th - np.linalg.solve(J.T @ (w[:, None] * J), J.T @ (w * r))
    R = np.column_stack([d**2 - (a * a).sum(1), 2.0 * a, -np.ones(8)])
    Q = R.T @ (w[:, None] * R)
    x = np.concatenate([[1.0], th, [th @ th]])

    def bound(c):
        rr = float(np.min(np.linalg.norm(a, axis=1) + np.sqrt(d**2 + np.sqrt(max(c, 0.0) / w))))
        return 1.0 + rr**2 + rr**4

    return cert, Q, x, th, cost, bound


def _range_reach(th, cost, f_max, rng, n_dirs=200):
    """Largest lifted distance of positions with cost <= f_max (bisection along directions)."""
    best = 0.0
    for _ in range(n_dirs):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        lo, hi = 0.0, 1e-3
        while cost(th + hi * u) <= f_max:
            hi *= 2.0
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if cost(th + mid * u) <= f_max else (lo, mid)
        t2 = th + lo * u
        best = max(best, float(np.linalg.norm(np.r_[t2 - th, t2 @ t2 - th @ th])))
    return best


@pytest.mark.parametrize("seed", [0, 1])
def test_radius_from_first_principles_nearly_attained(seed):
    """Every position of cost <= f + delta lies inside R_delta, and some lie beyond 0.75 R_delta:
    the bound is nearly attained here, so a wrong (too small) radius is visible."""
    cert, Q, x, th, cost, bound = _range_problem(seed)
    delta = trust.confidence_delta(0.999, 3)
    _, lifted = confidence.lifted_confidence_radius(cert, Q, x, delta, bound)
    reach = _range_reach(th, cost, cost(th) + delta, np.random.default_rng(seed))
    assert reach <= lifted and reach > 0.75 * lifted


def test_mutation_half_radius_is_caught(monkeypatch):
    """sdp.radius.lifted_radius scaled by 0.5: the first-principles check fails."""
    cert, Q, x, th, cost, bound = _range_problem(0)
    delta = trust.confidence_delta(0.999, 3)
    original = radius.lifted_radius
    monkeypatch.setattr(radius, "lifted_radius", lambda *a, **k: 0.5 * original(*a, **k))
    _, lifted = confidence.lifted_confidence_radius(cert, Q, x, delta, bound)
    reach = _range_reach(th, cost, cost(th) + delta, np.random.default_rng(0))
    assert reach > lifted


def test_confidence_radius_is_computed_only_where_it_is_used():
    """Default (no limit): not computed (inf: nothing proved; ~1 ms saved per pose), no gate; with
    ``always_conf_radius`` or a limit it is computed, and a limit below it refuses trust."""
    from autotight_ros.estimators import EstimatorConfig, StereoLocalizer
    from autotight_ros.geometry.stereo import project
    from autotight_ros.problems.wahba import PAPER_TABLE_II_CAMERA
    from autotight_ros.types import PointMap

    rng = np.random.default_rng(4)
    ids = np.arange(12)
    world = np.column_stack(
        [rng.uniform(-1.5, 1.5, 12), rng.uniform(-1, 1, 12), rng.uniform(2, 5, 12)]
    )
    px = project(PAPER_TABLE_II_CAMERA, world) + 0.5 * rng.normal(size=(12, 4))
    lmap = PointMap(ids, world)

    def run(**cfg):
        cfg = {"max_position_error_m": math.inf} | cfg  # table II noise: sigma above 0.1 m
        return StereoLocalizer(PAPER_TABLE_II_CAMERA, lmap, EstimatorConfig(**cfg)).localize(
            ids, px
        )

    plain = run()
    assert plain.certified and plain.trusted and not np.isfinite(plain.conf_radius_pos_m)
    full = run(always_conf_radius=True)
    assert full.trusted and np.isfinite(full.conf_radius_pos_m) and full.conf_radius_pos_m > 0
    tight = run(conf_radius_max_pos_m=0.5 * full.conf_radius_pos_m)
    assert tight.certified and not tight.trusted
    assert tight.conf_radius_pos_m == pytest.approx(full.conf_radius_pos_m)
    loose = run(conf_radius_max_pos_m=2.0 * full.conf_radius_pos_m)
    assert loose.trusted
