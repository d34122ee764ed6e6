"""Compiled stereo front end (kernels/stereo_front.py) against independent numpy functions:
``geometry.stereo.triangulate`` + ``estimators.stereo.information_matrices``, and the measurements
and drop reasons of ``StereoLocalizer`` (which uses the kernel) against them."""

import numpy as np
import pytest

from autotight_ros.estimators.stereo import MIN_DISPARITY_PX, StereoLocalizer, information_matrices
from autotight_ros.geometry.stereo import (
    DEFAULT_MIN_DISPARITY,
    intermediate_covariance,
    project,
    triangulate,
)
from autotight_ros.problems.wahba import PAPER_TABLE_II_CAMERA
from autotight_ros.types import PointMap, StereoCamera, WahbaMeasurements

CAM = PAPER_TABLE_II_CAMERA


def _kernel(cam, px):
    from autotight_ros.kernels.stereo_front import triangulate_weights

    return triangulate_weights(
        np.ascontiguousarray(px, dtype=float),
        cam.fu,
        cam.fv,
        cam.cu,
        cam.cv,
        cam.baseline,
        np.ascontiguousarray(intermediate_covariance(cam)),
        DEFAULT_MIN_DISPARITY,
    )


def _pixels(rng, n, depth=(1.0, 30.0)):
    p = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(-2, 2, n), rng.uniform(*depth, n)])
    return project(CAM, p) + rng.normal(scale=0.5, size=(n, 4))


@pytest.mark.parametrize("correlation", [0.0, 0.4])
def test_kernel_matches_triangulate_and_information_matrices(correlation):
    rng = np.random.default_rng(3)
    cam = StereoCamera(**{**CAM.__dict__, "pixel_correlation": correlation})
    px = _pixels(rng, 400, depth=(0.5, 200.0))
    # bad rows of every kind: NaN, inf, zero / negative / tiny disparity, huge pixels
    px[5, 1] = np.nan
    px[6, 3] = np.inf
    px[7, 2] = px[7, 0]
    px[8, 2] = px[8, 0] + 3.0
    px[9, 2] = px[9, 0] - 1e-12
    px[10] = [1e200, 1e200, 1e200 - 1e190, 1e200]
    points, covs, W, codes = _kernel(cam, px)
    tri = triangulate(cam, px)
    assert np.array_equal(codes == 1, ~np.all(np.isfinite(px), axis=1))
    assert np.array_equal(codes == 2, np.all(np.isfinite(px), axis=1) & ~tri.valid)
    np.testing.assert_allclose(points[tri.valid], tri.points[tri.valid], rtol=1e-13)
    np.testing.assert_allclose(covs[tri.valid], tri.covariances[tri.valid], rtol=1e-12, atol=0)
    W_ref, usable = information_matrices(tri.covariances[tri.valid])
    assert np.array_equal(codes[tri.valid] == 0, usable)
    assert (codes == 3).any(), "the huge-pixel row must be unusable"
    ok = codes[tri.valid] == 0
    np.testing.assert_allclose(
        W[tri.valid][ok], W_ref[ok], rtol=1e-9, atol=1e-12 * np.abs(W_ref[ok]).max()
    )
    assert np.all(W[codes != 0] == 0.0)


def _numpy_measurements(cam, point_map, ids, px):
    """Oracle of ``StereoLocalizer.measurements``: map lookup, ``geometry.stereo.triangulate``
    and ``information_matrices`` (numpy / LAPACK), with the same drop reasons."""
    from collections import Counter

    drops = Counter()
    landmarks, known = point_map.lookup(ids)
    if (~known).any():
        drops["unknown landmark id"] += int((~known).sum())
    tri = triangulate(cam, px[known], MIN_DISPARITY_PX)
    for why in tri.reasons:
        if why:
            drops[why] += 1
    landmarks, ids_k = landmarks[known][tri.valid], np.asarray(ids)[known][tri.valid]
    W, usable = information_matrices(tri.covariances[tri.valid])
    if not usable.all():
        drops["singular triangulation covariance (disparity too small or pixels too large)"] += int(
            (~usable).sum()
        )
    points = tri.points[tri.valid][usable]
    return WahbaMeasurements(landmarks[usable], points, W[usable], ids=ids_k[usable]), drops


def test_localizer_measurements_and_drop_reasons_match_the_numpy_functions():
    rng = np.random.default_rng(5)
    ids = np.arange(50, 80)
    world = rng.uniform(-5, 5, (30, 3)) + [0, 0, 12]
    pmap = PointMap(ids=ids, points=world)
    loc = StereoLocalizer(CAM, pmap)
    frames = [(ids[:20], project(CAM, world[:20]) + rng.normal(scale=0.4, size=(20, 4)))]
    bad = frames[0][1].copy()
    bad[3, 2] = bad[3, 0] + 1.0  # negative disparity
    bad[5, 1] = np.nan  # non-finite pixel
    bad[7] = [1e200, 1e200, 1e200 - 1e190, 1e200]  # singular covariance
    frames.append((ids[:20], bad))
    frames.append((np.append(ids[:19], 999), frames[0][1]))  # unknown id
    for fid, px in frames:
        m1, d1, e1 = loc.measurements(fid, px)
        m2, d2 = _numpy_measurements(CAM, pmap, fid, px)
        assert d1 == d2 and e1 == ""
        assert np.array_equal(m1.ids, m2.ids)
        np.testing.assert_array_equal(m1.landmarks, m2.landmarks)
        np.testing.assert_allclose(m1.points, m2.points, rtol=1e-13)
        np.testing.assert_allclose(
            m1.weights, m2.weights, rtol=1e-9, atol=1e-12 * np.abs(m2.weights).max()
        )
        a, b = loc.localize(fid, px), loc.estimator.estimate(m2)
        assert (a.status, a.certified, a.method) == (b.status, b.certified, b.method)
        np.testing.assert_allclose(a.pose.t, b.pose.t, atol=1e-9)
    assert sum(_numpy_measurements(CAM, pmap, *frames[1])[1].values()) == 3


def test_point_map_lookup_by_bisection():
    ids = np.array([40, 3, 17, -5, 1000])
    pts = np.arange(15, dtype=float).reshape(5, 3)
    m = PointMap(ids=ids, points=pts)
    got, known = m.lookup([17, 2, -5, 1001, 40, 3, 3])
    assert known.tolist() == [True, False, True, False, True, True, True]
    np.testing.assert_array_equal(got[known], pts[[2, 3, 0, 1, 1]])
    assert np.isnan(got[~known]).all()
    empty = PointMap(ids=np.zeros(0, dtype=np.int64), points=np.zeros((0, 3)))
    assert not empty.lookup([1, 2])[1].any()


def test_warm_ups_load_the_front_end_and_range_kernels():
    """The nodes' warm-ups (stereo: ``warm_up_wahba``, range: ``warm_up_range``) leave the stereo
    front end, the fused pixel-space check and the range-only fix kernel compiled, so a first
    real message does not compile."""
    import subprocess
    import sys

    code = (
        "from autotight_ros.kernels import range_certificate as r, stereo_front as s\n"
        "from autotight_ros.estimators.warmup import warm_up_range, warm_up_wahba\n"
        "from autotight_ros.estimators import EstimatorConfig, RangeOnlyEstimator, WahbaEstimator\n"
        "assert not r.certified_fix.signatures and not s.triangulate_weights.signatures\n"
        "warm_up_wahba(WahbaEstimator(EstimatorConfig()))\n"
        "assert s.triangulate_weights.signatures\n"
        "from autotight_ros.kernels import pixel_refine as p\n"
        "assert p.consistency_fit.signatures\n"
        "assert warm_up_range(RangeOnlyEstimator(EstimatorConfig())) > 0\n"
        "assert r.certified_fix.signatures\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)
