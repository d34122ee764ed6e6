"""Local solutions from random starts, certified or not, judged against the SDP optimum (fig. 19).

For every pose the replay produced, the pose's measurements are solved again with the estimators
directly: K times by the local solver from a random start followed by the certificate (strategy
``local_certify`` without SDP fallback), and once by the SDP (strategy ``sdp``). A start is
``global`` when its cost is within ``metrics.GLOBAL_COST_RTOL`` of the best cost known for that
pose (the SDP's extracted, polished solution or the best local one, whichever is lower: if the
relaxation is not tight the SDP candidate need not be optimal). Classes: tp = certified & global,
fp = certified & not global (must never happen), tn = not certified & not global, fn = not
certified & global.

Random starts: rotation uniform on SO(3) and position uniform in the bounding box of the
landmarks/anchors grown by ``START_BOX_MARGIN_M`` on each side.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from autotight_ros.estimators.config import EstimatorConfig
from autotight_ros.estimators.range_only import RangeOnlyEstimator
from autotight_ros.estimators.stereo import StereoLocalizer
from autotight_ros.estimators.wahba import WahbaEstimator
from autotight_ros.geometry.so3 import random_rotation
from autotight_ros.types import PointMap, Pose, RangeMeasurements, StereoCamera, WahbaMeasurements

from .metrics import classify, cost_roundoff, is_global

START_BOX_MARGIN_M = 1.0


def wahba_measurements(
    camera: StereoCamera, landmarks: PointMap, ids, pixels, front: StereoLocalizer | None = None
) -> WahbaMeasurements | None:
    """The node's own measurement model: ``StereoLocalizer.measurements`` (eqs 39-44); ``front``:
    a localizer of ``camera`` and ``landmarks`` built once (its constraints cost ~0.1 s)."""
    front = front or StereoLocalizer(camera, landmarks)
    meas, _, err = front.measurements(ids, pixels)
    return None if err or meas is None or len(meas) == 0 else meas


def _box(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return points.min(axis=0) - START_BOX_MARGIN_M, points.max(axis=0) + START_BOX_MARGIN_M


def _config(opts_params: dict, strategy: str) -> EstimatorConfig:
    base = EstimatorConfig(constraints=opts_params.get("constraints", "analytic"))
    # paper 000 VII-C: a local solution is certified by the eps-relaxed feasibility SDP of (9)
    return replace(base, strategy=strategy, sdp_fallback=False, certificate_sdp=True)


def study(records, rec, opts, anchors: PointMap | None) -> None:
    """Fill ``record.local_classes`` for every record with a pose (see module docstring)."""
    from tqdm import tqdm

    rng = np.random.default_rng(opts.seed + 1)
    constraints = opts.parameters.get("constraints", "analytic")
    if constraints == "templates":
        constraints = (
            "analytic"  # the study runs the estimators directly, without the node's loader
        )
    params = {"constraints": constraints}
    if opts.node == "stereo":
        local, sdp = (
            WahbaEstimator(_config(params, "local_certify")),
            WahbaEstimator(_config(params, "sdp")),
        )
        lo, hi = _box(rec.landmarks.points)
        front = StereoLocalizer(rec.camera, rec.landmarks)  # one front end for every record
    else:
        params["constraints"] = "primary" if constraints == "analytic" else constraints
        local = RangeOnlyEstimator(_config(params, "local_certify"))
        sdp = RangeOnlyEstimator(_config(params, "sdp"))
        lo, hi = _box(anchors.points)
    todo = [r for r in records if r.position is not None]
    for r in tqdm(
        todo,
        desc=f"local starts (K={opts.local_inits})",
        leave=False,
        disable=None if opts.progress else True,
    ):
        if opts.node == "stereo":
            ids, pixels = r._input.payload
            meas = wahba_measurements(rec.camera, rec.landmarks, ids, pixels, front)
        else:
            ids = [m.payload[0] for m in r._window]
            pts, known = anchors.lookup(ids)
            vals = np.array([m.payload[1] for m in r._window])
            meas = (
                RangeMeasurements(anchors=pts[known], ranges=vals[known]) if known.any() else None
            )
        if meas is None:
            continue
        ref = sdp.estimate(meas)
        r.sdp_svr, r.sdp_rdg = ref.svr, ref.rdg  # fig. 18: tightness of the relaxation itself
        results = []
        for _ in range(opts.local_inits):
            if opts.node == "stereo":
                init = Pose.from_world(random_rotation(rng), rng.uniform(lo, hi))
            else:
                init = rng.uniform(lo, hi)
            est = local.estimate(meas, init=init)
            if est.ok:
                results.append(est)
        costs = [e.cost for e in results] + ([ref.cost] if ref.ok and np.isfinite(ref.cost) else [])
        if not costs:
            continue
        best = min(costs)
        atol = (
            cost_roundoff(meas.weights, meas.landmarks, meas.points)
            if opts.node == "stereo"
            else 0.0
        )  # noise-free stereo costs are ~0 to round-off, of either sign
        classes: dict = {}
        for est in results:
            c = classify(est.certified, is_global(est.cost, best, atol))
            classes[c] = classes.get(c, 0) + 1
        r.local_classes = classes
