#!/usr/bin/env python3
"""Trusted and wrong? Stereo tag walls and UWB rooms, right map and two ids swapped; writes JSON
(docs/trust.md, "Tag walls and swapped ids").

- **Stereo tag walls**: 5-9 tag centres on a wall patch 0.6-1.5 m wide (``--width``; out of
  plane +- 1 cm),
  the camera 2-15 m in front of it looking at the patch (+-10 deg off the normal, roll +-10 deg),
  test camera (f 480 px, b 0.24 m), pixels with 1 px noise. ``right``: the map the pixels came
  from; ``swapped``: the map with two tags' positions exchanged (the pixels keep the truth).
- **UWB rooms**: 6-8 anchors in an 8 x 8 x 3 m room, the tag inside, sigma 0.05 m; ``swapped``:
  two anchors' positions exchanged in the map.

Each scene is localised by the node's estimators with the node's default parameters
(``make_stereo_localizer`` / ``make_range_localizer`` + ``RobustRangeLocalizer``, the parameter
defaults of ``STEREO_PARAMS`` / ``RANGE_PARAMS``). A trusted pose is **wrong** when it is more
than 0.5 m from the truth or more than 5 published position sigmas
(``e^T Sigma_pos^-1 e > 25``). Reported per family and distance bin: scenes, poses, certified,
trusted, wrong trusted (with the worst cases).

Usage: ``tools/trust_families.py [--scenes 100] [--seed 0] [--width 0.6 1.5] [--skip-range] [--skip-stereo]
[--max-position-error M] [--range-subset-check] [--range-only] [--max-distance D] [--conf-radius]
[--conf-max-pos M] [--conf-max-rot D] [--focal-error F] [--calib-sigma-focal PX]
[--tag-corners SIDE_M] [--error-bound-sigmas K] [--bins EDGE ...]
[--out tools/results/trust_families.json]``.
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from autotight_ros.estimators.range_robust import (  # noqa: E402
    RobustRangeConfig,
    RobustRangeLocalizer,
)
from autotight_ros.nodes.estimator_factory import (  # noqa: E402
    make_range_localizer,
    make_stereo_localizer,
)
from autotight_ros.nodes.range_localizer import RANGE_PARAMS  # noqa: E402
from autotight_ros.nodes.stereo_localizer import STEREO_PARAMS  # noqa: E402
from autotight_ros.types import PointMap  # noqa: E402
from autotight_ros.validation.trust_scenes import (  # noqa: E402
    CAM,
    CONF_LIMITS,
    RANGE_SIGMA,
    WRONG_M,
    WRONG_SIGMAS,
    swap_two,
    tag_wall,
    uwb_room,
)
from autotight_ros.validation.trust_scenes import is_wrong as _wrong  # noqa: E402

STEREO_BINS = ((2.0, 5.0), (5.0, 10.0), (10.0, 15.0))


def _defaults(params) -> dict:
    return {p.name: p.default for p in params}


def _row() -> dict:
    return {
        "scenes": 0,
        "poses": 0,
        "certified": 0,
        "trusted": 0,
        "wrong_trusted": 0,
        "wrong_trusted_over_5_sigma": 0,
        "not_trusted_because": {},
        "worst": [],
    }


REASONS = (
    ("pixel likelihood ratio", "pixels prefer another pose"),
    ("second pixel-space minimum", "planar twin within delta-chi2"),
    ("leave-one-out", "leave-one-out: one anchor not predicted by the others"),
    ("inconsistent", "inconsistent with the noise model"),
    ("min_trusted_measurements", "too few landmarks"),
    ("confidence radius", "confidence radius"),
    ("mirror", "mirror twin"),
    ("position uncertainty above the error limit", "position uncertainty above the error limit"),
    ("ambiguous: another subset", "another subset of the ranges consistent elsewhere"),
    ("ids swapped in the map", "two anchors' ranges exchanged: consistent elsewhere"),
    ("> max_error_m", "99 % ellipse above max_error_m"),
)


def _count_reason(row: dict, e) -> None:
    if not e.certified:
        key = "not certified"
    else:
        key = next((name for pat, name in REASONS if pat in e.reason), "other")
    row["not_trusted_because"][key] = row["not_trusted_because"].get(key, 0) + 1


def run_stereo(
    scenes: int,
    rng,
    width_m: tuple[float, float],
    overrides: dict | None = None,
    bins=STEREO_BINS,
    focal_error: float = 0.0,
    draw_only: bool = False,
    tag_size_m: float = 0.0,
) -> dict:
    """Tag-wall families per distance bin (``draw_only``: the scenes are drawn, not solved, so
    that the UWB rooms after them are those of the full run); ``overrides``: EstimatorConfig
    fields replaced in the
    node's configuration (e.g. ``max_position_error_m``, the calibration sigmas);
    ``focal_error``: the pixels come from a camera whose focal length is ``1 + focal_error``
    times the nominal one (the localizer keeps the nominal camera)."""
    pix_cam = dataclasses.replace(CAM, fu=CAM.fu * (1 + focal_error), fv=CAM.fv * (1 + focal_error))
    params = _defaults(STEREO_PARAMS)
    out, est = {}, None
    for z0, z1 in bins:
        for family in ("right", "swapped"):
            row = _row()
            for _ in range(scenes):
                pose, pts, px = tag_wall(rng, z0, z1, width_m, pix_cam, tag_size_m)
                swapped = []
                if family == "swapped" and tag_size_m > 0:  # two tags: all four corners
                    tags, swapped = swap_two(rng, pts.reshape(-1, 4, 3))
                    pts = tags.reshape(-1, 3)
                elif family == "swapped":
                    pts, swapped = swap_two(rng, pts)
                if draw_only:
                    continue
                ids = np.arange(len(pts))
                loc = make_stereo_localizer(params, CAM, PointMap(ids, pts), estimator=est)
                if overrides:
                    loc.config = dataclasses.replace(loc.config, **overrides)
                est = loc.estimator
                e = loc.localize(ids, px)
                position = None if e.pose is None else e.pose.position
                cov = None if e.covariance is None else e.covariance[:3, :3]
                _tally(
                    row,
                    e,
                    position,
                    pose.position,
                    cov,
                    {
                        "landmarks": len(pts),
                        "swapped": swapped,
                        "chi2": float(e.chi2),
                        "pixel_lr": float(e.pixel_lr),
                        "conf_radius_pos_m": float(e.conf_radius_pos_m),
                        "conf_radius_rot_deg": float(e.conf_radius_rot_deg),
                    },
                )
            if draw_only:
                continue
            out[f"{family} {z0:g}-{z1:g} m"] = _finish(row)
            print("stereo", family, f"{z0:g}-{z1:g} m", json.dumps(row), flush=True)
    return out


def _tally(row: dict, e, position, truth, cov, details: dict) -> None:
    """Count one estimate into ``row``: scenes, poses, certified, trusted, the refusal reason,
    and a trusted-and-wrong pose (``_wrong``) with ``details`` among the worst."""
    row["scenes"] += 1
    if not (e.ok and position is not None):
        return
    row["poses"] += 1
    row["certified"] += bool(e.certified)
    if not e.trusted:
        _count_reason(row, e)
        return
    row["trusted"] += 1
    err = np.asarray(position, dtype=float) - truth
    wrong, sig = _wrong(err, cov)
    if "conf_radius_pos_m" in details and math.isfinite(details["conf_radius_pos_m"]):
        # per trusted pose: (conf pos, conf rot, error m, wrong): the gate's table (_conf_table)
        row.setdefault("conf", []).append(
            [
                details["conf_radius_pos_m"],
                details["conf_radius_rot_deg"],
                float(np.linalg.norm(err)),
                bool(wrong),
            ]
        )
    if wrong:
        row["wrong_trusted"] += 1
        row["wrong_trusted_over_5_sigma"] += sig > WRONG_SIGMAS
        row["worst"].append({"error_m": float(np.linalg.norm(err)), "sigmas": sig} | details)


def _finish(row: dict) -> dict:
    """The five worst trusted-and-wrong poses, largest error first, and the trusted fraction."""
    row["worst"] = sorted(row["worst"], key=lambda w: -w["error_m"])[:5]
    row["trusted_fraction"] = row["trusted"] / max(row["scenes"], 1)
    if "conf" in row:
        c = np.array(row["conf"], dtype=float).reshape(-1, 4)
        row["conf_summary"] = {
            "median_pos_m": float(np.median(c[:, 0])),
            "median_rot_deg": float(np.median(c[:, 1])),
            "error_outside_pos_radius": int(np.sum(c[:, 2] > c[:, 0])),
        }
    return row


def _conf_table(rows: dict) -> dict:
    """Per family: trusted and trusted-and-wrong poses if the gate were at each of
    :data:`CONF_LIMITS` (from the recorded radii of the trusted poses without the gate)."""
    out = {}
    for name, row in rows.items():
        c = np.array(row.get("conf", []), dtype=float).reshape(-1, 4)
        out[name] = {
            f"{lp:g} m / {lr:g} deg": {
                "trusted": int(np.sum((c[:, 0] <= lp) & (c[:, 1] <= lr))),
                "wrong": int(np.sum((c[:, 0] <= lp) & (c[:, 1] <= lr) & (c[:, 3] > 0))),
            }
            for lp, lr in CONF_LIMITS
        }
    return out


def run_range(scenes: int, rng, subset_check: bool = False) -> dict:
    """UWB room families; ``subset_check``: EstimatorConfig.range_subset_check on."""
    params = _defaults(RANGE_PARAMS)
    out, est = {}, None
    for family in ("right", "swapped"):
        row = _row()
        for _ in range(scenes):
            A, x, r = uwb_room(rng)
            na = len(A)
            swapped = []
            if family == "swapped":
                A, swapped = swap_two(rng, A)
            ids = np.arange(na)
            base = make_range_localizer(params, PointMap(ids, A), estimator=est)
            if subset_check:
                base.config = dataclasses.replace(base.config, range_subset_check=True)
            est = base.estimator
            loc = RobustRangeLocalizer(
                base,
                RobustRangeConfig(
                    enabled=bool(params["robust"]),
                    max_outlier_fraction=float(params["max_outlier_fraction"]),
                    # the node's gate, as with a calibration file (the simulated ranges have
                    # no offset to calibrate)
                    max_error_m=float(params["max_error_m"]),
                ),
            )
            e = loc.localize(ids, r, sigmas=np.full(na, RANGE_SIGMA))
            _tally(
                row,
                e,
                e.position,
                x,
                e.covariance,
                {
                    "anchors": na,
                    "swapped": swapped,
                    "outlier_ids": [int(i) for i in e.outlier_ids],
                    "robust": e.robust,
                },
            )
        out[f"{family} 6-8 anchors"] = _finish(row)
        print("range", family, json.dumps(row), flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", type=int, default=100, help="per family and bin")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skip-range", action="store_true")
    ap.add_argument("--skip-stereo", action="store_true")
    ap.add_argument(
        "--range-only",
        action="store_true",
        help="solve only the UWB families, in the rooms of the full run (stereo scenes drawn, "
        "not solved)",
    )
    ap.add_argument("--width", type=float, nargs=2, default=(0.6, 1.5), help="wall width range [m]")
    ap.add_argument(
        "--max-position-error",
        type=float,
        default=None,
        help="EstimatorConfig.max_position_error_m for the stereo families (0: no such gate; "
        "default: the node's)",
    )
    ap.add_argument(
        "--range-subset-check",
        action="store_true",
        help="EstimatorConfig.range_subset_check for the UWB families (default off)",
    )
    ap.add_argument(
        "--max-distance", type=float, default=15.0, help="skip stereo bins starting beyond [m]"
    )
    ap.add_argument(
        "--conf-radius",
        action="store_true",
        help="compute the confidence radius of every stereo pose (always_conf_radius) and "
        "tabulate trusted / wrong at the gate limits CONF_LIMITS",
    )
    ap.add_argument("--conf-max-pos", type=float, default=None, help="conf_radius_max_pos_m")
    ap.add_argument("--conf-max-rot", type=float, default=None, help="conf_radius_max_rot_deg")
    ap.add_argument(
        "--focal-error", type=float, default=0.0, help="pixels from a focal length x (1 + F)"
    )
    ap.add_argument(
        "--calib-sigma-focal", type=float, default=None, help="calib_sigma_focal_px declared"
    )
    ap.add_argument(
        "--bins",
        type=float,
        nargs="+",
        default=None,
        help="stereo distance bin edges [m] (default 2 5 10 15)",
    )
    ap.add_argument(
        "--error-bound-sigmas", type=float, default=None, help="EstimatorConfig.error_bound_sigmas"
    )
    ap.add_argument(
        "--tag-corners",
        type=float,
        default=0.0,
        help="tag side [m]: map and pixels hold the 4 corners of every tag (0: centres only)",
    )
    ap.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).resolve().parent / "results" / "trust_families.json",
    )
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    t0 = time.time()
    doc: dict = {
        "command": "tools/trust_families.py " + " ".join(argv or sys.argv[1:]),
        "wrong": f"> {WRONG_M} m or > {WRONG_SIGMAS} published position sigmas",
        "wall_width_m": list(args.width),
        "tag_corners_m": args.tag_corners,
    }
    if not args.skip_stereo:
        over = {}
        if args.max_position_error is not None:
            over["max_position_error_m"] = args.max_position_error or math.inf
        if args.conf_radius:
            over["always_conf_radius"] = True
        if args.conf_max_pos is not None:
            over["conf_radius_max_pos_m"] = args.conf_max_pos or math.inf
        if args.conf_max_rot is not None:
            over["conf_radius_max_rot_deg"] = args.conf_max_rot or math.inf
        if args.calib_sigma_focal is not None:
            over["calib_sigma_focal_px"] = args.calib_sigma_focal
        if args.error_bound_sigmas is not None:
            over["error_bound_sigmas"] = args.error_bound_sigmas
        edges = args.bins
        all_bins = STEREO_BINS if not edges else tuple(zip(edges[:-1], edges[1:]))
        bins = tuple(b for b in all_bins if b[0] < args.max_distance)
        doc["stereo"] = run_stereo(
            args.scenes,
            rng,
            tuple(args.width),
            over,
            bins,
            args.focal_error,
            draw_only=args.range_only,
            tag_size_m=args.tag_corners,
        )
        if args.range_only:
            del doc["stereo"]
        if args.conf_radius and not args.range_only:
            doc["conf_gate"] = _conf_table(doc["stereo"])
    if not args.skip_range:
        doc["range"] = run_range(args.scenes, rng, args.range_subset_check)
    doc["seconds"] = time.time() - t0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    wrong = sum(
        r["wrong_trusted"] for part in ("stereo", "range") for r in doc.get(part, {}).values()
    )
    return 0 if wrong == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
