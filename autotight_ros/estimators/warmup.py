"""Warm-up of the compiled kernels before the first real pose (cold start).

A kernel is compiled, or loaded from numba's on-disk cache, at its first
call; that first call would otherwise land on the first real measurement (compile: ~20-40 s once
per install; load from cache: ~0.3-1 s per process, docs/performance.md). :func:`warm_up_wahba`
runs an estimator on two fixed synthetic stereo problems (one below and one above
``BOTH_STARTS_BELOW`` landmarks, so both initial-guess paths run; each once without and once with an
initial pose, so both the fused and the general path load) and returns the seconds it took;
the node calls it at start-up. It also loads the SDP interior-point kernel (``kernels.sdp_ipm``), which
local_certify only reaches through its SDP fallback.
"""

from __future__ import annotations

import time

import numpy as np

WARMUP_LANDMARKS = (8, 20)


def warm_up_wahba(estimator) -> float:
    """Run ``estimator.estimate`` once per size of ``WARMUP_LANDMARKS``; seconds spent. The
    estimates are discarded; nothing is cached besides the kernels."""
    from autotight_ros.kernels.sdp_ipm import warm_up as warm_up_sdp
    from autotight_ros.kernels.sdp_post import warm_up as warm_up_sdp_post
    from autotight_ros.problems.wahba import simulate_stereo

    started = time.perf_counter()
    warm_up_sdp()  # the SDP fallback's interior-point kernel
    warm_up_sdp_post()  # and its fused per-pose call (sdp.fast)
    rng = np.random.default_rng(0)
    for n in WARMUP_LANDMARKS:
        gt, meas = simulate_stereo(rng, noise=1.0, n_landmarks=n)
        estimator.estimate(meas)
        # with an initial pose too: the compiled local step specialises on it
        estimator.estimate(meas, init=gt)
    warm_up_stereo_front()
    return time.perf_counter() - started


def warm_up_stereo_front() -> None:
    """Compile / load ``kernels.stereo_front`` (the stereo node's triangulation) on two rows,
    and the fused pixel-space check (``kernels.pixel_refine.consistency_fit``) on six landmarks
    seen from the identity pose."""
    from autotight_ros.estimators.pixel_consistency import refine
    from autotight_ros.kernels.stereo_front import triangulate_weights
    from autotight_ros.types import Pose, StereoCamera

    px = np.array([[700.0, 400.0, 650.0, 400.0], [600.0, 300.0, 590.0, 300.0]])
    triangulate_weights(px, 480.0, 480.0, 640.0, 360.0, 0.24, np.eye(3), 0.0)
    cam = StereoCamera(fu=480.0, fv=480.0, cu=320.0, cv=240.0, baseline=0.24)
    pts = np.array([[x, y, 4.0 + 0.3 * x] for x in (-1.0, 0.0, 1.0) for y in (-0.5, 0.5)])
    pixels = np.column_stack(
        [
            480.0 * pts[:, 0] / pts[:, 2] + 320.0,
            480.0 * pts[:, 1] / pts[:, 2] + 240.0,
            480.0 * (pts[:, 0] - 0.24) / pts[:, 2] + 320.0,
            480.0 * pts[:, 1] / pts[:, 2] + 240.0,
        ]
    )
    refine(cam, pts, pixels + 0.3, Pose(C=np.eye(3), t=np.zeros(3)), restart_above=1e9, delta=20.0)


def warm_up_range(estimator) -> float:
    """Run a range-only ``estimator.estimate`` on one synthetic 8-anchor fix (compiles / loads
    the range kernels, ``kernels/range_certificate.py`` among them); seconds spent."""
    from autotight_ros.problems.range_only import RangeOnlyLifter

    started = time.perf_counter()
    _, meas = RangeOnlyLifter(n_positions=1, lifting="z", d=3).simulate(
        np.random.default_rng(0), noise=0.05, n_anchors=8
    )
    estimator.estimate(meas[0])
    return time.perf_counter() - started
