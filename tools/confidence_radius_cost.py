#!/usr/bin/env python3
"""Cost and tightness of the stereo confidence radius (docs/trust.md, "Certified confidence
radius"); writes JSON.

Frames: 12 landmarks 2-5 m, test camera, 1 px (``validation.confidence_reach.random_frame``, the test's draw).
Interleaved in one process: ``StereoLocalizer.localize`` with the default configuration and with
``always_conf_radius`` (the difference is the radius' cost on the pose), and
``trust.wahba_confidence_radius`` alone; tightness: the published radius against the largest
distance of a pose within delta found by the test's bisection (its own cost).

Usage: ``tools/confidence_radius_cost.py [--frames 8] [--reps 15]
[--out tools/results/confidence_radius_cost.json]``.
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from autotight_ros.estimators import EstimatorConfig, StereoLocalizer, trust  # noqa: E402
from autotight_ros.types import PointMap  # noqa: E402
from autotight_ros.validation import confidence_reach as oracle  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--reps", type=int, default=15)
    ap.add_argument(
        "--out",
        type=Path,
        default=ROOT / "tools" / "results" / "confidence_radius_cost.json",
    )
    args = ap.parse_args(argv)
    ids = np.arange(12)
    frames = [oracle.random_frame(s) for s in range(1, args.frames + 1)]
    cfgs = {
        "default": EstimatorConfig(),
        "always_conf_radius": EstimatorConfig(always_conf_radius=True),
    }
    locs = {
        k: [StereoLocalizer(oracle.CAM, PointMap(ids, w), c) for w, _ in frames]
        for k, c in cfgs.items()
    }
    ms: dict[str, list[float]] = {"default": [], "always_conf_radius": [], "radius_alone": []}
    delta = trust.confidence_delta(0.999, 6)
    for rep in range(args.reps + 1):
        for k, (_, px) in enumerate(frames):
            for name in cfgs:
                t0 = time.perf_counter()
                e = locs[name][k].localize(ids, px)
                if rep:
                    ms[name].append((time.perf_counter() - t0) * 1e3)
            meas = locs["default"][k].measurements(ids, px)[0]
            t0 = time.perf_counter()
            trust.wahba_confidence_radius(locs["default"][k].estimator, meas, e, delta)
            if rep:
                ms["radius_alone"].append((time.perf_counter() - t0) * 1e3)
    tight = []
    for k, (w, px) in enumerate(frames):
        loc = StereoLocalizer(oracle.CAM, PointMap(ids, w), cfgs["always_conf_radius"])
        e = loc.localize(ids, px)
        meas = loc.measurements(ids, px)[0]
        f_max = oracle.wahba_cost(meas, e.pose.C, e.pose.position) + delta
        rp, rr = oracle.reach(meas, e.pose.C, e.pose.position, f_max, np.random.default_rng(k))
        tight.append(
            {
                "conf_radius_pos_m": e.conf_radius_pos_m,
                "conf_radius_rot_deg": e.conf_radius_rot_deg,
                "reach_pos_m": rp,
                "reach_rot_deg": rr,
            }
        )
    doc = {
        "command": "tools/confidence_radius_cost.py " + " ".join(argv or sys.argv[1:]),
        "load_average": os.getloadavg(),
        "median_ms": {k: float(np.median(v)) for k, v in ms.items()},
        "p10_ms": {k: float(np.percentile(v, 10)) for k, v in ms.items()},
        "tightness": tight,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(json.dumps({k: doc[k] for k in ("load_average", "median_ms", "p10_ms")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
