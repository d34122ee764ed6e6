#!/usr/bin/env python3
"""Half-split covariance check (``autotight_ros.validation.half_split``) on the STAR-loc stereo
runs and starrynight under ``../shared/datasets``; writes JSON.

Usage: ``tools/half_split_check.py [--datasets ../shared/datasets] [--max-frames 300]
[--runs RUN ...] [--max-position-error M] [--skip-starrynight] [--conf-radius]
[--conf-max-pos M] [--conf-max-rot D] [--noise ground-truth|half-split] [--second-half]
[--noise-file PARAMS.yaml] [--out tools/results/half_split.json]``.

Noise model: ``ground-truth`` (default) the run's pixel sigma from ground-truth residuals
(``StarlocRun.pixel_sigma``; starrynight: the dataset's); ``half-split`` fitted on the FIRST half
of each run's frames without ground truth (``calibration.stereo_noise.fit_half_split_noise``) and
scored on the unseen SECOND half; ``--second-half`` scores the ground-truth model on the same
second halves; ``--noise-file`` a params YAML of ``autotight-calibrate`` (validated) for all runs.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from autotight_ros.calibration.stereo_noise import fit_half_split_noise, read_noise_params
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
        default=None,
        help="EstimatorConfig.max_position_error_m [m] (default: the node's, 0.5; 0: no limit)",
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
    ap.add_argument("--noise", choices=("ground-truth", "half-split"), default="ground-truth")
    ap.add_argument("--second-half", action="store_true", help="score the second half only")
    ap.add_argument("--noise-file", type=Path, default=None, help="stereo params YAML")
    ap.add_argument(
        "--out", type=Path, default=Path(__file__).resolve().parent / "results" / "half_split.json"
    )
    args = ap.parse_args(argv)
    out = {"command": "tools/half_split_check.py " + " ".join(argv or sys.argv[1:]), "runs": {}}
    t0 = time.time()
    config = EstimatorConfig(
        max_position_error_m=EstimatorConfig.max_position_error_m
        if args.max_position_error is None
        else args.max_position_error or math.inf,
        always_conf_radius=args.conf_radius,
        conf_radius_max_pos_m=args.conf_max_pos or math.inf,
        conf_radius_max_rot_deg=args.conf_max_rot or math.inf,
    )
    noise_file = read_noise_params(args.noise_file) if args.noise_file else None
    root = args.datasets / "starloc"
    if root.is_dir():
        runs = args.runs or [n for n, k in starloc.available_runs(root).items() if "stereo" in k]
        for name in runs:
            run = starloc.load_run(root, name)
            frames = [(ids, px, truth) for _, ids, px, truth in run.stereo_frames()]
            res = _score(run.camera, run.landmarks, frames, args, config, noise_file)
            out["runs"][f"starloc/{name}"] = res
            print(name, json.dumps(res), flush=True)
    sn = args.datasets / "starrynight" / "dataset3.mat"
    if sn.is_file() and not args.skip_starrynight:
        data = load_starrynight(sn)
        steps = data.steps_with_min_visible(4)
        frames = [(*data.observations(k), data.camera_pose(k)) for k in steps]
        lm = PointMap(data.landmark_ids, data.landmarks)
        res = _score(data.camera, lm, frames, args, config, noise_file)
        out["runs"]["starrynight"] = res
        print("starrynight", json.dumps(res), flush=True)
    out["seconds"] = time.time() - t0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    return 0


def _score(camera, landmarks, frames, args, config, noise_file) -> dict:
    """half_split of ``frames`` under the chosen noise model (module docstring)."""
    fit: dict = {}
    if noise_file is not None:
        camera = replace(
            camera,
            sigma_u=noise_file["pixel_sigma_u"],
            sigma_v=noise_file["pixel_sigma_v"],
            pixel_correlation=noise_file["pixel_correlation"],
        )
    if args.noise == "half-split" or args.second_half:
        first, frames = frames[: len(frames) // 2], frames[len(frames) // 2 :]
    if args.noise == "half-split" and noise_file is None:
        try:
            hs = fit_half_split_noise(camera, landmarks, [(i, p) for i, p, _ in first])
        except ValueError as err:
            fit = {"fitted": False, "reason": str(err)}
        else:
            camera = replace(camera, sigma_u=hs.sigma_u, sigma_v=hs.sigma_v)
            fit = {"fitted": True, "scale": hs.scale, "converged": hs.converged}
            fit |= {"split_frames": hs.n_split_frames, "history": hs.history}
    res = half_split(camera, landmarks, frames, max_frames=args.max_frames, config=config)
    noise = {"sigma_u": camera.sigma_u, "sigma_v": camera.sigma_v}
    return res | {"noise": noise | {"pixel_correlation": camera.pixel_correlation} | fit}


if __name__ == "__main__":
    sys.exit(main())
