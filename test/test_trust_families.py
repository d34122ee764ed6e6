"""Trusted means right on the trust families (docs/trust.md, "Tag walls and swapped ids"):
each rule is tested with the rule removed (the family then shows a trusted wrong pose) and with it
(none); the range leave-one-out test and the declared calibration uncertainty on their own."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from autotight_ros.estimators import (
    EstimatorConfig,
    RangeLocalizer,
    StereoLocalizer,
    consistency,
    trust,
)
from autotight_ros.estimators.range_robust import RobustRangeConfig, RobustRangeLocalizer
from autotight_ros.geometry.so3 import exp_so3
from autotight_ros.geometry.stereo import project
from autotight_ros.types import Estimate, PointMap, Pose, RangeMeasurements, Status, StereoCamera
from autotight_ros.validation import trust_scenes as ts


def _walls(n, z0, z1, seed, config, estimator=None):
    """(trusted, trusted and wrong) over ``n`` right-map tag walls (the tool's scenes)."""
    rng = np.random.default_rng(seed)
    trusted = wrong = 0
    for _ in range(n):
        truth, pts, px = ts.tag_wall(rng, z0, z1)
        ids = np.arange(len(pts))
        loc = StereoLocalizer(ts.CAM, PointMap(ids, pts), config, estimator=estimator)
        estimator = loc.estimator
        e = loc.localize(ids, px)
        if not e.trusted:
            continue
        trusted += 1
        err = e.pose.position - truth.position
        wrong += ts.is_wrong(err, e.covariance[:3, :3])[0]
    return trusted, wrong


@pytest.fixture(scope="module")
def stereo_estimator():
    return StereoLocalizer(ts.CAM, PointMap(np.arange(1), np.zeros((1, 3)))).estimator


def test_error_limit_removes_trusted_wrong_walls(stereo_estimator):
    """Narrow walls 5-10 m away: without the position-error limit some trusted poses are more
    than 0.5 m off (within their covariance); with the default 0.5 m limit none."""
    assert EstimatorConfig().max_position_error_m == 0.5  # default: the 0.5 m gate
    off = EstimatorConfig(max_position_error_m=math.inf)
    cfg = dataclasses.replace(off, max_position_error_m=0.5)
    t_off, w_off = _walls(12, 5.0, 10.0, 1, off, stereo_estimator)
    t_on, w_on = _walls(12, 5.0, 10.0, 1, cfg, stereo_estimator)
    assert w_off >= 1 and t_off >= w_off
    assert w_on == 0


def test_error_bound_reason_and_value():
    e = Estimate(status=Status.CERTIFIED, certified=True, consistent=True, n_measurements=9)
    e.pose = Pose(C=np.eye(3), t=np.zeros(3))
    e.covariance = np.diag([0.2**2, 0.01, 0.01, 1e-4, 1e-4, 1e-4])
    assert trust.position_error_bound(e.covariance, 5.0) == pytest.approx(1.0)
    out = trust.decide(e, math.inf, math.inf, 4, max_error_m=0.5, error_sigmas=5.0)
    assert out.confident is False and trust.PRECISION_NOTE in out.reason
    e2 = dataclasses.replace(e, reason="", confident=None)
    e2.covariance = np.diag([0.05**2] * 3 + [1e-4] * 3)
    assert trust.decide(e2, math.inf, math.inf, 4, max_error_m=0.5).trusted


def _rooms_trust(rooms, subset_check=True):
    trusted = wrong = 0
    est = None
    cfg = EstimatorConfig(constraints="primary", range_subset_check=subset_check)
    for A, x, r in rooms:
        ids = np.arange(len(A))
        base = RangeLocalizer(PointMap(ids, A), cfg, estimator=est)
        est = base.estimator
        # without the rule: neither the opt-in test of every fix nor the consensus' default
        # test of fixes that rejected ranges
        sub = "rejected" if subset_check else "never"
        loc = RobustRangeLocalizer(base, RobustRangeConfig(max_error_m=1.0, subset_check=sub))
        e = loc.localize(ids, r, sigmas=np.full(len(A), ts.RANGE_SIGMA))
        if e.trusted:
            trusted += 1
            wrong += ts.is_wrong(np.asarray(e.position) - x, e.covariance)[0]
    return trusted, wrong


def test_subset_alternative_removes_trusted_wrong_swapped_rooms(monkeypatch):
    """UWB rooms with two anchors swapped (seed 0, the tool's draw order after 100 right-map
    rooms): with the subset rule none trusted and wrong; with it removed some are."""
    rng = np.random.default_rng(0)
    for _ in range(100):
        ts.uwb_room(rng)
    rooms = []
    for _ in range(80):
        A, x, r = ts.uwb_room(rng)
        A, _ = ts.swap_two(rng, A)
        rooms.append((A, x, r))
    assert _rooms_trust(rooms)[1] == 0
    assert EstimatorConfig().range_subset_check is False  # default: off
    assert _rooms_trust(rooms, subset_check=False)[1] >= 1
    monkeypatch.setattr(trust, "assess_range_subsets", lambda est, *a, **k: est)
    assert _rooms_trust(rooms)[1] >= 1


def test_subset_rule_keeps_most_right_rooms():
    rng = np.random.default_rng(5)
    rooms = [ts.uwb_room(rng) for _ in range(40)]
    trusted, wrong = _rooms_trust(rooms)
    assert wrong == 0 and trusted >= 32


def _fix(A, r, s, x0):
    """Least-squares range fix by scipy (shares nothing with the estimators)."""
    res = least_squares(lambda p: (r - np.linalg.norm(A - p, axis=1)) / s, x0, xtol=1e-12)
    return res.x


def test_range_leave_one_out_names_the_short_range(monkeypatch):
    """One range 5 sigma short among 8: the chi-square test passes it, the leave-one-out test
    names the anchor; with the test removed the fix is consistent."""
    rng = np.random.default_rng(3)
    A = np.column_stack([rng.uniform(-4, 4, 8), rng.uniform(-4, 4, 8), rng.uniform(0.3, 3, 8)])
    x = np.array([0.3, -0.5, 1.2])
    s = np.full(8, 0.05)
    r = np.linalg.norm(A - x, axis=1) + 0.3 * s * rng.normal(size=8)
    ids = np.arange(10, 18)
    clean = RangeMeasurements(anchors=A, ranges=r, sigmas=s, ids=ids)
    assert consistency.range_leave_one_out(clean, _fix(A, r, s, x)) is None
    r_bad = r.copy()
    r_bad[6] -= 0.25
    e = RangeLocalizer(PointMap(ids, A)).localize(ids, r_bad, sigmas=s)
    assert e.certified and e.chi2 <= e.chi2_bound  # the chi-square test alone passes it
    assert e.consistent is False and "leave-one-out (anchor 16" in e.reason
    monkeypatch.setattr(consistency, "range_leave_one_out", lambda *a, **k: None)
    assert RangeLocalizer(PointMap(ids, A)).localize(ids, r_bad, sigmas=s).consistent is True


def test_range_leave_one_out_false_alarms_at_its_level():
    """Model noise, 6-8 anchors: the leave-one-out test (Bonferroni at 0.999) flags at most
    a few in 400 (expected <= 0.1 %)."""
    rng = np.random.default_rng(11)
    flagged = 0
    for _ in range(400):
        A, x, r = ts.uwb_room(rng)
        s = np.full(len(A), ts.RANGE_SIGMA)
        m = RangeMeasurements(anchors=A, ranges=r, sigmas=s)
        flagged += consistency.range_leave_one_out(m, _fix(A, r, s, x)) is not None
    assert flagged <= 3


def _cloud(rng, camera, n=12):
    C = exp_so3(rng.normal(size=3) * 0.3)
    t = rng.normal(size=3) * 0.5
    p_cam = np.column_stack(
        [rng.uniform(-1.5, 1.5, n), rng.uniform(-1, 1, n), rng.uniform(2, 5, n)]
    )
    world = (p_cam + t) @ C
    return Pose(C=C, t=t), world, project(camera, p_cam) + rng.normal(size=(n, 4))


def test_declared_calibration_uncertainty_widens_the_covariance(stereo_estimator):
    rng = np.random.default_rng(7)
    _, world, px = _cloud(rng, ts.CAM)
    ids = np.arange(len(world))
    base = EstimatorConfig(max_position_error_m=math.inf)
    e0 = StereoLocalizer(ts.CAM, PointMap(ids, world), base, stereo_estimator).localize(ids, px)
    cfg = dataclasses.replace(
        base, calib_sigma_focal_px=10.0, calib_sigma_principal_px=3.0, calib_sigma_baseline_m=0.005
    )
    e1 = StereoLocalizer(ts.CAM, PointMap(ids, world), cfg, stereo_estimator).localize(ids, px)
    assert e0.trusted and e1.trusted
    diff = e1.covariance - e0.covariance
    assert np.linalg.eigvalsh(0.5 * (diff + diff.T))[0] > -1e-12
    assert np.trace(e1.covariance[:3, :3]) > 1.5 * np.trace(e0.covariance[:3, :3])
    assert e1.chi2 <= e0.chi2  # the calibration is a nuisance parameter of the pixel test


def test_miscalibration_within_the_declared_uncertainty_is_not_rejected(stereo_estimator):
    """Pixels from a camera whose focal length is 3 % longer than the nominal one: declared
    (sigma 3 %), the poses stay consistent and within 5 published sigmas; undeclared, most
    trusted poses are more than 5 sigmas off."""
    true_cam = dataclasses.replace(ts.CAM, fu=ts.CAM.fu * 1.03, fv=ts.CAM.fv * 1.03)
    base = EstimatorConfig(max_position_error_m=math.inf)
    declared = dataclasses.replace(base, calib_sigma_focal_px=0.03 * ts.CAM.fu)
    rng = np.random.default_rng(9)
    counts = {"base": [0, 0, 0], "declared": [0, 0, 0]}  # consistent, trusted, > 5 sigma
    for _ in range(25):
        truth, world, px = _cloud(rng, true_cam)
        ids = np.arange(len(world))
        for name, cfg in (("base", base), ("declared", declared)):
            loc = StereoLocalizer(ts.CAM, PointMap(ids, world), cfg, stereo_estimator)
            e = loc.localize(ids, px)
            c = counts[name]
            c[0] += bool(e.consistent)
            if e.trusted:
                c[1] += 1
                err = e.pose.position - truth.position
                c[2] += ts.is_wrong(err, e.covariance[:3, :3])[1] > 5.0
    assert counts["declared"][0] >= 24 and counts["declared"][1] >= 24
    assert counts["declared"][2] == 0
    assert counts["base"][2] >= 10


def test_camera_calibration_sigmas_are_validated():
    with pytest.raises(ValueError, match="calib_sigma_focal_px"):
        EstimatorConfig(calib_sigma_focal_px=-1.0)
    with pytest.raises(ValueError, match="max_position_error_m"):
        EstimatorConfig(max_position_error_m=0.0)


def test_camera_type_unchanged():
    assert StereoCamera(fu=1.0, fv=1.0, cu=0.0, cv=0.0, baseline=0.1).sigma_u == 1.0


def test_planar_twin_is_covered_by_the_covariance_under_a_limit(stereo_estimator):
    """A wall with a planar twin within delta-chi2: without a limit (max_position_error_m inf)
    the pose is refused (twin);
    with a (loose) limit the covariance is widened to hold the twin's pixel-space minimum and
    the pose is trusted; the twin then lies within 1.01 published sigmas of the estimate."""
    rng = np.random.default_rng(0)
    loose = EstimatorConfig(max_position_error_m=1e3)
    for _ in range(40):
        _, pts, px = ts.tag_wall(rng, 2.0, 5.0)
        ids = np.arange(len(pts))
        free = EstimatorConfig(max_position_error_m=math.inf)
        plain = StereoLocalizer(ts.CAM, PointMap(ids, pts), free, stereo_estimator)
        e0 = plain.localize(ids, px)
        if e0.certified and e0.consistent and e0.pixel_twin_lr <= 22.46:
            break
    else:
        pytest.fail("no planar twin among 40 walls")
    assert not e0.trusted and "planar twin" in e0.reason
    e1 = StereoLocalizer(ts.CAM, PointMap(ids, pts), loose, stereo_estimator).localize(ids, px)
    assert e1.trusted and "planar twin" not in e1.reason
    D = trust.twin_difference(ts.CAM, pts, px, e1.pose, e1.pose)
    assert D is not None and np.linalg.norm(D) > 0
    assert float(D @ np.linalg.solve(e1.covariance, D)) <= 1.01
    # the twin's extra spread is in the covariance: not narrower than without the twin term
    assert np.trace(e1.covariance) >= np.trace(e0.covariance) * (1 - 1e-9)
