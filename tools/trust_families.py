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

Usage: ``tools/trust_families.py [--scenes 100] [--seed 0] [--width 0.6 1.5] [--skip-range]
[--out tools/results/trust_families.json]``.
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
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
from autotight_ros.geometry.so3 import exp_so3  # noqa: E402
from autotight_ros.geometry.stereo import project  # noqa: E402
from autotight_ros.nodes.estimator_factory import (  # noqa: E402
    make_range_localizer,
    make_stereo_localizer,
)
from autotight_ros.nodes.range_localizer import RANGE_PARAMS  # noqa: E402
from autotight_ros.nodes.stereo_localizer import STEREO_PARAMS  # noqa: E402
from autotight_ros.types import PointMap, Pose, StereoCamera  # noqa: E402

CAM = StereoCamera(fu=480.0, fv=480.0, cu=320.0, cv=240.0, baseline=0.24, sigma_u=1.0, sigma_v=1.0)
STEREO_BINS = ((2.0, 5.0), (5.0, 10.0), (10.0, 15.0))
WRONG_M, WRONG_SIGMAS = 0.5, 5.0
RANGE_SIGMA = 0.05


def _defaults(params) -> dict:
    return {p.name: p.default for p in params}


def tag_wall(
    rng, z0: float, z1: float, width_m: tuple[float, float] = (0.6, 1.5)
) -> tuple[Pose, np.ndarray, np.ndarray]:
    """(camera pose, tag centres (N,3) world, pixels (N,4)) of one wall scene (module docstring);
    the world is the camera frame of a reference camera looking at the wall along +z."""
    n = int(rng.integers(5, 10))
    width = rng.uniform(*width_m)
    dist = rng.uniform(z0, z1)
    while True:
        pts = np.column_stack(
            [
                rng.uniform(-width / 2, width / 2, n),
                rng.uniform(-width / 3, width / 3, n),
                dist + rng.uniform(-0.01, 0.01, n),
            ]
        )
        if np.linalg.matrix_rank(pts[:, :2] - pts[:, :2].mean(0), tol=0.05) == 2:
            break
    tilt = np.deg2rad(rng.uniform(-10, 10, 3))
    C = exp_so3(tilt)  # camera turned off the wall normal
    centre = np.array([0.0, 0.0, dist])
    p = centre - C.T @ np.array([0.0, 0.0, dist])  # looks at the patch centre
    pose = Pose(C=C, t=C @ p)
    p_cam = (pts - p) @ C.T
    px = project(CAM, p_cam) + rng.normal(size=(n, 4)) * np.array([1.0, 1.0, 1.0, 1.0])
    return pose, pts, px


def swap_two(rng, points: np.ndarray) -> tuple[np.ndarray, list[int]]:
    i, j = (int(v) for v in rng.choice(len(points), 2, replace=False))
    out = points.copy()
    out[[i, j]] = out[[j, i]]
    return out, [i, j]


def _wrong(err: np.ndarray, cov: np.ndarray | None) -> tuple[bool, float]:
    m2 = math.inf
    if cov is not None:
        try:
            m2 = float(err @ np.linalg.solve(cov, err))
        except np.linalg.LinAlgError:
            pass
    return bool(np.linalg.norm(err) > WRONG_M or m2 > WRONG_SIGMAS**2), math.sqrt(m2)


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
    ("inconsistent", "inconsistent with the noise model"),
    ("min_trusted_measurements", "too few landmarks"),
    ("confidence radius", "confidence radius"),
    ("mirror", "mirror twin"),
)


def _count_reason(row: dict, e) -> None:
    if not e.certified:
        key = "not certified"
    else:
        key = next((name for pat, name in REASONS if pat in e.reason), "other")
    row["not_trusted_because"][key] = row["not_trusted_because"].get(key, 0) + 1


def run_stereo(scenes: int, rng, width_m: tuple[float, float]) -> dict:
    params = _defaults(STEREO_PARAMS)
    out, est = {}, None
    for z0, z1 in STEREO_BINS:
        for family in ("right", "swapped"):
            row = _row()
            for _ in range(scenes):
                pose, pts, px = tag_wall(rng, z0, z1, width_m)
                swapped = []
                if family == "swapped":
                    pts, swapped = swap_two(rng, pts)
                ids = np.arange(len(pts))
                loc = make_stereo_localizer(params, CAM, PointMap(ids, pts), estimator=est)
                est = loc.estimator
                e = loc.localize(ids, px)
                row["scenes"] += 1
                if not (e.ok and e.pose is not None):
                    continue
                row["poses"] += 1
                row["certified"] += bool(e.certified)
                if not e.trusted:
                    _count_reason(row, e)
                    continue
                row["trusted"] += 1
                err = e.pose.position - pose.position
                cov = None if e.covariance is None else e.covariance[:3, :3]
                wrong, sig = _wrong(err, cov)
                if wrong:
                    row["wrong_trusted"] += 1
                    row["wrong_trusted_over_5_sigma"] += sig > WRONG_SIGMAS
                    row["worst"].append(
                        {
                            "error_m": float(np.linalg.norm(err)),
                            "sigmas": sig,
                            "landmarks": len(pts),
                            "swapped": swapped,
                            "chi2": float(e.chi2),
                            "pixel_lr": float(e.pixel_lr),
                        }
                    )
            row["worst"] = sorted(row["worst"], key=lambda w: -w["error_m"])[:5]
            row["trusted_fraction"] = row["trusted"] / max(row["scenes"], 1)
            out[f"{family} {z0:g}-{z1:g} m"] = row
            print("stereo", family, f"{z0:g}-{z1:g} m", json.dumps(row), flush=True)
    return out


def run_range(scenes: int, rng) -> dict:
    params = _defaults(RANGE_PARAMS)
    out, est = {}, None
    for family in ("right", "swapped"):
        row = _row()
        for _ in range(scenes):
            na = int(rng.integers(6, 9))
            A = np.column_stack(
                [rng.uniform(-4, 4, na), rng.uniform(-4, 4, na), rng.uniform(0.3, 3.0, na)]
            )
            x = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(0.5, 2.0)])
            r = np.linalg.norm(A - x, axis=1) + RANGE_SIGMA * rng.normal(size=na)
            swapped = []
            if family == "swapped":
                A, swapped = swap_two(rng, A)
            ids = np.arange(na)
            base = make_range_localizer(params, PointMap(ids, A), estimator=est)
            est = base.estimator
            loc = RobustRangeLocalizer(
                base,
                RobustRangeConfig(
                    enabled=bool(params["robust"]),
                    max_outlier_fraction=float(params["max_outlier_fraction"]),
                ),
            )
            e = loc.localize(ids, r, sigmas=np.full(na, RANGE_SIGMA))
            row["scenes"] += 1
            if not (e.ok and e.position is not None):
                continue
            row["poses"] += 1
            row["certified"] += bool(e.certified)
            if not e.trusted:
                _count_reason(row, e)
                continue
            row["trusted"] += 1
            err = np.asarray(e.position, dtype=float) - x
            wrong, sig = _wrong(err, e.covariance)
            if wrong:
                row["wrong_trusted"] += 1
                row["wrong_trusted_over_5_sigma"] += sig > WRONG_SIGMAS
                row["worst"].append(
                    {
                        "error_m": float(np.linalg.norm(err)),
                        "sigmas": sig,
                        "anchors": na,
                        "swapped": swapped,
                        "outlier_ids": [int(i) for i in e.outlier_ids],
                        "robust": e.robust,
                    }
                )
        row["worst"] = sorted(row["worst"], key=lambda w: -w["error_m"])[:5]
        row["trusted_fraction"] = row["trusted"] / max(row["scenes"], 1)
        out[f"{family} 6-8 anchors"] = row
        print("range", family, json.dumps(row), flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", type=int, default=100, help="per family and bin")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skip-range", action="store_true")
    ap.add_argument("--width", type=float, nargs=2, default=(0.6, 1.5), help="wall width range [m]")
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
        "stereo": run_stereo(args.scenes, rng, tuple(args.width)),
    }
    if not args.skip_range:
        doc["range"] = run_range(args.scenes, rng)
    doc["seconds"] = time.time() - t0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    wrong = sum(
        r["wrong_trusted"] for part in ("stereo", "range") for r in doc.get(part, {}).values()
    )
    return 0 if wrong == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
