"""Evaluate the core estimators on starrynight: certified fraction, camera-position RMSE, timing.

Usage: PYTHONPATH=. .venv/bin/python tools/starrynight_core_eval.py [--strategy sdp] [--every 1]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from autotight_ros.datasets.starrynight import load_starrynight
from autotight_ros.estimators import EstimatorConfig, StereoLocalizer
from autotight_ros.types import PointMap

DEFAULT_PATH = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "starrynight" / "dataset3.mat"


def evaluate(path, strategy: str = "local_certify", every: int = 1, min_visible: int = 4,
             constraints: str = "analytic") -> dict:
    data = load_starrynight(path)
    loc = StereoLocalizer(data.camera, PointMap(data.landmark_ids, data.landmarks),
                          EstimatorConfig(strategy=strategy, constraints=constraints))
    steps = data.steps_with_min_visible(min_visible)[::every]
    certified, errors, totals, fast, reasons = 0, [], [], 0, []
    for k in steps:
        ids, pixels = data.observations(k)
        est = loc.localize(ids, pixels, stamp=float(data.t[k]))
        certified += est.certified
        fast += est.method.endswith(("least_squares", "projected", "family_newton"))
        totals.append(est.timings.get("total", np.nan))
        if est.pose is not None:
            errors.append(np.linalg.norm(est.position - data.camera_pose(k).position))
        if not est.certified:
            reasons.append((int(k), est.status, est.reason))
    errors = np.asarray(errors)
    return {
        "steps": len(steps), "certified_fraction": certified / max(len(steps), 1),
        "position_rmse_m": float(np.sqrt(np.mean(errors**2))) if len(errors) else float("nan"),
        "p50_ms": float(np.nanmedian(totals)), "p95_ms": float(np.nanpercentile(totals, 95)),
        "fast_certificate_fraction": fast / max(len(steps), 1), "not_certified": reasons,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--path", default=str(DEFAULT_PATH))
    ap.add_argument("--strategy", default="local_certify", choices=("local_certify", "sdp"))
    ap.add_argument("--constraints", default="analytic", choices=("analytic", "primary", "templates"))
    ap.add_argument("--every", type=int, default=1, help="use every n-th eligible step")
    args = ap.parse_args(argv)
    if not Path(args.path).is_file():
        print(f"starrynight data not found at {args.path}", file=sys.stderr)
        return 2
    r = evaluate(args.path, args.strategy, args.every, constraints=args.constraints)
    print(f"strategy {args.strategy}, constraints {args.constraints}: {r['steps']} steps with >= 4 "
          f"landmarks")
    print(f"certified: {100 * r['certified_fraction']:.1f} %  (fast certificate, no SDP: "
          f"{100 * r['fast_certificate_fraction']:.1f} %)")
    print(f"camera-position RMSE: {r['position_rmse_m']:.4f} m")
    print(f"per pose: p50 {r['p50_ms']:.2f} ms, p95 {r['p95_ms']:.2f} ms")
    for k, status, reason in r["not_certified"][:20]:
        print(f"  step {k}: {status}: {reason}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
