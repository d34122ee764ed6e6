#!/usr/bin/env python3
"""Half-split covariance check (``autotight_ros.validation.half_split``) on the STAR-loc stereo
runs and starrynight under ``../shared/datasets``; writes JSON.

Usage: ``tools/half_split_check.py [--datasets ../shared/datasets] [--max-frames 300]
[--runs RUN ...] [--max-position-error M] [--skip-starrynight] [--conf-radius]
[--conf-max-pos M] [--conf-max-rot D]
[--out tools/results/half_split.json]``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from autotight_ros.datasets import starloc
from autotight_ros.datasets.starrynight import load_starrynight
from autotight_ros.estimators import EstimatorConfig
from autotight_ros.types import PointMap
from autotight_ros.validation.half_split import half_split


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--datasets", type=Path, default=Path("../shared/datasets"))
    ap.add_argument("--max-frames", type=int, default=300)
    ap.add_argument("--runs", nargs="*", default=None, help="STAR-loc runs (default: all stereo)")
    ap.add_argument(
        "--max-position-error",
        type=float,
        default=0.0,
        help="EstimatorConfig.max_position_error_m [m] (0: the default, no limit)",
    )
    ap.add_argument("--skip-starrynight", action="store_true")
    ap.add_argument(
        "--conf-radius",
        action="store_true",
        help="compute the confidence radius of every pose (always_conf_radius) and report it",
    )
    ap.add_argument(
        "--conf-max-pos", type=float, default=0.0, help="conf_radius_max_pos_m (0: off)"
    )
    ap.add_argument(
        "--conf-max-rot", type=float, default=0.0, help="conf_radius_max_rot_deg (0: off)"
    )
    ap.add_argument(
        "--out", type=Path, default=Path(__file__).resolve().parent / "results" / "half_split.json"
    )
    args = ap.parse_args(argv)
    out = {"command": "tools/half_split_check.py " + " ".join(argv or sys.argv[1:]), "runs": {}}
    t0 = time.time()
    config = EstimatorConfig(
        max_position_error_m=args.max_position_error or math.inf,
        always_conf_radius=args.conf_radius,
        conf_radius_max_pos_m=args.conf_max_pos or math.inf,
        conf_radius_max_rot_deg=args.conf_max_rot or math.inf,
    )
    root = args.datasets / "starloc"
    if root.is_dir():
        runs = args.runs or [n for n, k in starloc.available_runs(root).items() if "stereo" in k]
        for name in runs:
            run = starloc.load_run(root, name)
            frames = ((ids, px, truth) for _, ids, px, truth in run.stereo_frames())
            res = half_split(
                run.camera, run.landmarks, frames, max_frames=args.max_frames, config=config
            )
            out["runs"][f"starloc/{name}"] = res
            print(name, json.dumps(res), flush=True)
    sn = args.datasets / "starrynight" / "dataset3.mat"
    if sn.is_file() and not args.skip_starrynight:
        data = load_starrynight(sn)
        steps = data.steps_with_min_visible(4)[: args.max_frames]
        frames = ((*data.observations(k), data.camera_pose(k)) for k in steps)
        res = half_split(
            data.camera, PointMap(data.landmark_ids, data.landmarks), frames, config=config
        )
        out["runs"]["starrynight"] = res
        print("starrynight", json.dumps(res), flush=True)
    out["seconds"] = time.time() - t0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
