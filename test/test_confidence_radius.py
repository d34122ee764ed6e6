"""The stereo confidence radius from first principles (docs/certificate-radius.md, "Confidence
radius"): every pose whose Wahba cost is within delta of the estimate's, found here with the
test's own cost, lies inside the published ``conf_radius_pos_m`` / ``conf_radius_rot_deg``; near a
planar wall's second minimum as well; a radius scaled down is caught."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from autotight_ros.estimators import EstimatorConfig, StereoLocalizer, trust
from autotight_ros.estimators.pixel_consistency import twin_start
from autotight_ros.geometry.so3 import exp_so3
from autotight_ros.geometry.stereo import project
from autotight_ros.types import PointMap, Pose
from autotight_ros.validation import trust_scenes as ts
from autotight_ros.validation.confidence_reach import CAM, chart_move, reach, wahba_cost
from autotight_ros.validation.confidence_reach import random_frame as _frame

DELTA = trust.confidence_delta(0.999, 6)
ALWAYS = EstimatorConfig(always_conf_radius=True)


def _solved(world, px, camera=CAM, config=ALWAYS):
    ids = np.arange(len(world))
    loc = StereoLocalizer(camera, PointMap(ids, world), config)
    e = loc.localize(ids, px)
    return e, loc.measurements(ids, px)[0]


def _check(e, meas, seed):
    C, p = e.pose.C, e.pose.position
    f = wahba_cost(meas, C, p)
    return reach(meas, C, p, f + DELTA, np.random.default_rng(seed))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_every_pose_within_delta_is_inside_the_published_radius(seed):
    e, meas = _solved(*_frame(seed))
    assert e.certified and math.isfinite(e.conf_radius_pos_m)
    reach_p, reach_r = _check(e, meas, seed)
    assert reach_p <= e.conf_radius_pos_m and reach_r <= e.conf_radius_rot_deg
    # nearly attained within the proof's slack (measured 0.26-0.35 in position): a bound scaled
    # by 0.2 is below what the test reaches
    assert reach_p > 0.2 * e.conf_radius_pos_m and reach_r > 0.2 * e.conf_radius_rot_deg


def test_mutation_scaled_confidence_bound_is_caught(monkeypatch):
    """The same first-principles check sees a confidence bound scaled by 0.2."""
    real = trust.linear_confidence_bounds

    def scaled(*args, **kw):
        return tuple(0.2 * r for r in real(*args, **kw))

    monkeypatch.setattr(trust, "linear_confidence_bounds", scaled)
    e, meas = _solved(*_frame(1))
    reach_p, reach_r = _check(e, meas, 1)
    assert reach_p > e.conf_radius_pos_m or reach_r > e.conf_radius_rot_deg


def _wahba_minimum(meas, start: Pose):
    """Local minimum of the test's Wahba cost from ``start`` (scipy least squares on whitened
    residuals): (C, p, cost)."""
    W = 0.5 * (meas.weights + np.swapaxes(meas.weights, 1, 2))
    Lc = np.linalg.cholesky(W)

    def res(xi):
        C, p = chart_move(start.C, start.position, xi)
        e = (meas.landmarks - p) @ C.T - meas.points
        return np.einsum("kji,kj->ki", Lc, e).reshape(-1)

    sol = least_squares(res, np.zeros(6), xtol=1e-12, ftol=1e-12, gtol=1e-12)
    C, p = chart_move(start.C, start.position, sol.x)
    return C, p, wahba_cost(meas, C, p)


def test_second_minimum_within_delta_is_inside_the_radius():
    """Narrow tag walls 5-10 m away (the trust families): where the planar twin is a second
    minimum of the Wahba cost within delta of the estimate's, it lies inside the published
    radius (so a gate below its distance refuses the pose); at least one such scene occurs."""
    rng = np.random.default_rng(4)
    found = 0
    for _ in range(40):
        _, pts, px = ts.tag_wall(rng, 5.0, 10.0)
        e, meas = _solved(pts, px, ts.CAM)
        if not e.certified or e.pose is None:
            continue
        C, p = e.pose.C, e.pose.position
        twin = twin_start(meas.landmarks, C, p)
        if twin is None:
            continue
        C2, p2, f2 = _wahba_minimum(meas, twin)
        dist = float(np.linalg.norm(p2 - p))
        if dist > 0.05 and f2 <= wahba_cost(meas, C, p) + DELTA:
            found += 1
            assert dist <= e.conf_radius_pos_m
            gated = dataclasses.replace(ALWAYS, conf_radius_max_pos_m=0.5 * dist)
            assert not _solved(pts, px, ts.CAM, gated)[0].trusted
    assert found >= 1


def test_declared_focal_error_is_inside_the_radius():
    """Pixels from a camera with a 3 % longer focal length, 12 landmarks 2-5 m: with the 3 %
    declared (``calib_sigma_focal_px``), every trusted pose is within its confidence radius and
    within 5 published sigmas; the radius is wider than without the declaration."""
    true_cam = dataclasses.replace(CAM, fu=CAM.fu * 1.03, fv=CAM.fv * 1.03)
    declared = dataclasses.replace(ALWAYS, calib_sigma_focal_px=0.03 * CAM.fu)
    trusted = 0
    for seed in range(12):
        rng = np.random.default_rng(100 + seed)
        C = exp_so3(rng.normal(size=3) * 0.5)
        p = rng.normal(size=3)
        p_cam = np.column_stack(
            [rng.uniform(-1.5, 1.5, 12), rng.uniform(-1, 1, 12), rng.uniform(2, 5, 12)]
        )
        world = p_cam @ C + p
        px = project(true_cam, p_cam) + rng.normal(size=(12, 4))
        e, _ = _solved(world, px, CAM, declared)
        plain, _ = _solved(world, px, CAM, ALWAYS)
        if plain.certified and e.certified:
            assert e.conf_radius_pos_m > plain.conf_radius_pos_m
        if not e.trusted:
            continue
        trusted += 1
        err = e.pose.position - p
        assert np.linalg.norm(err) <= e.conf_radius_pos_m
        assert float(err @ np.linalg.solve(e.covariance[:3, :3], err)) <= 25.0
    assert trusted >= 9
