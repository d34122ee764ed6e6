"""``autotight-calibrate BAG --node stereo --out params.yaml``: noise of a recording, from itself.

stereo: pixel sigma_u, sigma_v and the left/right correlation by the fixed point of
``calibration/stereo_noise.py`` (post-fit residuals of certified poses, RANSAC on; ``--method
half-split``: the scale fitted to the difference of two estimates from disjoint landmark halves,
``fit_half_split_noise``, which also sees map error: the model the precision gate needs, with
the start sigma's shape); writes a ROS 2
params YAML (``stereo_localizer: ros__parameters: {pixel_sigma_u, pixel_sigma_v,
pixel_correlation, ransac}``) that the node (``--ros-args --params-file``) and ``autotight-replay
--params`` load. range: the range sigma and one bias per anchor by the joint robust solve of
``calibration/range_noise.py``; writes the per-anchor calibration file
(``calibration/range_calibration_file.py``: bias and sigma per anchor; ``--calibration-out``,
default ``<out stem>.calibration.yaml`` beside ``--out``) and a params YAML that sets
``range_localizer.range_sigma`` and ``range_localizer.calibration_file`` (absolute path). When the
bag carries a ground-truth tag position (a mocap run), the file also gets ``position_sigma_m``, the
position-level error floor of ``calibration/range_position_floor.py``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path


def _yaml(node_name: str, params: dict) -> str:
    import yaml

    return yaml.safe_dump({node_name: {"ros__parameters": params}}, sort_keys=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="autotight-calibrate", description=__doc__.split("\n\n")[0])
    p.add_argument("bag", type=Path)
    p.add_argument("--node", choices=("stereo", "range"), default="stereo")
    p.add_argument("--out", type=Path, required=True, help="params YAML to write")
    p.add_argument(
        "--start-sigma", type=float, default=None, help="stereo: start of the fixed point [px]"
    )
    p.add_argument("--max-frames", type=int, default=300)
    p.add_argument(
        "--method",
        choices=("residuals", "half-split"),
        default="residuals",
        help="stereo: post-fit residual fixed point or half-split scale fit",
    )
    p.add_argument("--max-iterations", type=int, default=8)
    p.add_argument(
        "--calibration-out",
        type=Path,
        default=None,
        help="range: per-anchor calibration file (default: <out stem>.calibration.yaml)",
    )
    p.add_argument(
        "--tag-height",
        action="store_true",
        help="range: also declare the tag height (median ground-truth tag height, its std "
        "floored at 0.05 m; a tag at a constant height, e.g. on a ground robot)",
    )
    args = p.parse_args(argv)
    from .mcap_io import BagError, read_recording

    try:
        rec, _ = read_recording(args.bag)
        if args.node == "stereo":
            params, report = _stereo(rec, args)
            text = _yaml("stereo_localizer", params)
        else:
            params, report = _range(rec, args)
            text = _yaml("range_localizer", params)
    except (BagError, ValueError, OSError) as err:
        print(f"autotight-calibrate: error: {err}", file=sys.stderr)
        return 1
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(json.dumps(report, indent=1, default=float))
    return 0


def _stereo(rec, args) -> tuple[dict, dict]:
    from dataclasses import replace

    import numpy as np

    from autotight_ros.calibration.stereo_noise import calibrate_stereo

    if rec.camera is None or rec.landmarks is None or not rec.frames:
        raise ValueError(f"{args.bag} has no stereo frames, camera and landmark map")
    cam = (
        rec.camera
        if args.start_sigma is None
        else replace(rec.camera, sigma_u=args.start_sigma, sigma_v=args.start_sigma)
    )
    if getattr(args, "method", "residuals") == "half-split":
        from autotight_ros.calibration.stereo_noise import fit_half_split_noise

        frames = [(f.ids, f.pixels) for f in rec.frames]
        if len(frames) > args.max_frames:
            idx = np.linspace(0, len(frames) - 1, args.max_frames).astype(int)
            frames = [frames[k] for k in idx]
        hs = fit_half_split_noise(cam, rec.landmarks, frames)
        params = dict(hs.params(), ransac=True)
        report = {"node": "stereo", "method": "half-split", **params, "scale": hs.scale}
        report |= {"converged": hs.converged, "split_frames": hs.n_split_frames}
        return params, report | {"history": hs.history}
    noise = calibrate_stereo(
        cam,
        rec.landmarks,
        ((f.ids, f.pixels) for f in rec.frames),
        max_iterations=args.max_iterations,
        max_frames=args.max_frames,
    )
    params = dict(noise.params(), ransac=True)
    report = {
        "node": "stereo",
        **params,
        "iterations": noise.iterations,
        "converged": noise.converged,
        "n_frames": noise.n_frames,
        "n_residuals": noise.n_residuals,
        "history": noise.history,
    }
    return params, report


def range_calibration(rec, position_floor: bool = True, tag_height: bool = False):
    """(RangeNoise, RangeCalibration, PositionFloor or None) of a recording, as this CLI writes
    it: per-anchor bias and sigma (calibration/range_noise.py) and, when the recording carries a
    ground-truth tag position and ``position_floor``, the position floor
    (calibration/range_position_floor.py)."""
    from autotight_ros.calibration.range_noise import calibrate_ranges

    if rec.anchors is None or not rec.ranges:
        raise ValueError(f"{rec.name or 'recording'} has no ranges and anchor map")
    noise = calibrate_ranges(
        rec.anchors, [r.anchor_id for r in rec.ranges], [r.range for r in rec.ranges]
    )
    cal, floor = noise.calibration(), None
    if position_floor and any(r.gt_position is not None for r in rec.ranges):  # a mocap run
        import numpy as np

        from autotight_ros.calibration.range_position_floor import measure_position_floor

        gt = np.array(
            [np.nan * np.ones(3) if r.gt_position is None else r.gt_position for r in rec.ranges],
            dtype=float,
        )
        var = np.array([r.variance for r in rec.ranges], dtype=float)
        try:
            floor = measure_position_floor(
                rec.anchors,
                [r.anchor_id for r in rec.ranges],
                [r.range for r in rec.ranges],
                np.sqrt(np.where(var > 0, var, noise.sigma**2)),
                gt,
                cal,
            )
        except ValueError as err:
            print(f"autotight-calibrate: no position floor: {err}", file=sys.stderr)
        if floor is not None and floor.sigma_m > 0:
            cal = dataclasses.replace(cal, position_sigma=floor.sigma_m)
    if tag_height:  # the declared height of the tag (ground robot) from the ground truth
        from autotight_ros.calibration.range_tag_height import declared_tag_height

        gz = [r.gt_position[2] for r in rec.ranges if r.gt_position is not None]
        z0, sz = declared_tag_height(gz)
        cal = dataclasses.replace(cal, tag_height=z0, tag_height_sigma=sz)
    return noise, cal, floor


def _range(rec, args) -> tuple[dict, dict]:
    from autotight_ros.calibration.range_calibration_file import write_range_calibration

    if rec.anchors is None or not rec.ranges:
        raise ValueError(f"{args.bag} has no ranges and anchor map")
    noise, cal, floor = range_calibration(rec, tag_height=bool(args.tag_height))
    cal_path = args.calibration_out or args.out.with_name(args.out.stem + ".calibration.yaml")
    cal_path = write_range_calibration(cal_path, cal).resolve()
    params = {"range_sigma": float(noise.sigma), "calibration_file": str(cal_path)}
    report = {
        "node": "range",
        **params,
        "bias_m": {str(k): v for k, v in noise.bias.items()},
        "sigma_m": {str(k): v for k, v in noise.sigma_by_anchor.items()},
        "n_windows": noise.n_windows,
        "converged": noise.converged,
        "position_floor": None if floor is None else dataclasses.asdict(floor),
    }
    return params, report


if __name__ == "__main__":
    sys.exit(main())
