#!/usr/bin/env python3
"""Why a run's range fixes cannot be trusted, and what anchor geometry would fix it.

For every node window of a STAR-loc run (``bags.range_robust_eval.node_windows``, every anchor
heard) at the mocap tag position x: the Fisher information of the anchors heard
(``J^T W J``, J the unit vectors (x - a_k) / |x - a_k|, W = 1 / sigma^2, paper 000 eq 26
linearised) and from it the 99 % semi-axis of the position ellipse, plain and with one common
range offset unknown (no calibration file); and the mirror twin of x through the anchors'
least-squares plane with its noise-free delta-chi2 ``sum_k ((|x - a_k| - |x_m - a_k|) / s)^2``
(the node refuses a fix whose twin lies within delta-chi2 9). numpy only.

Then the node's localizer (``RobustRangeLocalizer``, node defaults without a calibration file:
``max_error_m`` 1 m, offset-free gate) on ranges simulated at the mocap positions with the same
sigma, for the run's anchors and with one anchor added ``--extra-dz`` above the anchors' mean
height at their centroid (``--extra-xy`` moves it): how many fixes become trusted.

``tools/range_geometry_study.py --run loop-3d_s5 [--sigma 0.1] [--max-windows 400]
[--out tools/results/range_geometry_loop-3d_s5.json]``
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

CHI2_3_99 = 11.344866730144373  # chi2(3) 0.99 quantile
MIRROR_DCHI2 = 9.0  # the node's mirror-ambiguity threshold


def fisher_semi_axes(A: np.ndarray, x: np.ndarray, sigma: float) -> tuple[float, float, float]:
    """(99 % semi-axis plain, with a common offset unknown, z std) [m] at x (inf: singular)."""
    u = (x[None] - A) / np.linalg.norm(x[None] - A, axis=1, keepdims=True)
    out = []
    for J in (u, np.hstack([u, np.ones((len(A), 1))])):
        info = J.T @ J / sigma**2
        try:
            cov = np.linalg.inv(info)[:3, :3]
        except np.linalg.LinAlgError:
            out.append((math.inf, math.inf))
            continue
        lam = np.linalg.eigvalsh(cov)
        out.append((math.sqrt(CHI2_3_99 * max(lam[-1], 0.0)), math.sqrt(max(cov[2, 2], 0.0))))
    return out[0][0], out[1][0], out[0][1]


def mirror_dchi2(A: np.ndarray, x: np.ndarray, sigma: float) -> tuple[float, float]:
    """(noise-free delta-chi2 of the mirror twin of x through the anchors' plane, |x - x_m|)."""
    c = A.mean(axis=0)
    n = np.linalg.svd(A - c)[2][-1]
    xm = x - 2.0 * float(n @ (x - c)) * n
    d = np.linalg.norm(x[None] - A, axis=1) - np.linalg.norm(xm[None] - A, axis=1)
    return float(np.sum((d / sigma) ** 2)), float(np.linalg.norm(x - xm))


def _percent(v) -> float:
    v = list(v)
    return 100.0 * sum(v) / len(v) if v else math.nan


def simulated_trust(A: np.ndarray, truth: list[np.ndarray], sigma: float, seed: int) -> dict:
    """Trusted % / RMSE / max of the node's default localizer on ranges simulated at ``truth``."""
    from autotight_ros.estimators import EstimatorConfig, RangeLocalizer
    from autotight_ros.estimators.range_robust import RobustRangeConfig, RobustRangeLocalizer
    from autotight_ros.types import PointMap

    rng = np.random.default_rng(seed)
    ids = np.arange(len(A))
    loc = RobustRangeLocalizer(
        RangeLocalizer(PointMap(ids, A), EstimatorConfig()),
        RobustRangeConfig(max_error_m=1.0, uncalibrated=True),
    )
    err, why = [], {}
    for x in truth:
        r = np.linalg.norm(A - x[None], axis=1) + sigma * rng.normal(size=len(A))
        e = loc.localize(ids, r, sigmas=np.full(len(A), sigma))
        if e.trusted:
            err.append(float(np.linalg.norm(np.asarray(e.position) - x)))
        else:
            key = "mirror" if "mirror" in (e.reason or "") else "other"
            key = "max_error_m" if "max_error_m" in (e.reason or "") else key
            why[key] = why.get(key, 0) + 1
    return {
        "fixes": len(truth),
        "percent_trusted": 100.0 * len(err) / len(truth) if truth else math.nan,
        "rmse_trusted_m": float(np.sqrt(np.mean(np.square(err)))) if err else math.nan,
        "max_trusted_m": max(err, default=math.nan),
        "not_trusted_because": why,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--datasets", type=Path, default=Path("../shared/datasets"))
    ap.add_argument("--run", default="loop-3d_s5")
    ap.add_argument("--sigma", type=float, default=0.1, help="range sigma [m]")
    ap.add_argument("--max-windows", type=int, default=400)
    ap.add_argument("--extra-dz", type=float, default=2.0, help="added anchor: height offset [m]")
    ap.add_argument("--extra-xy", type=float, nargs=2, default=(0.0, 0.0))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    from autotight_ros.bags.convert_starloc import convert_starloc
    from autotight_ros.bags.range_robust_eval import node_windows

    rec = convert_starloc(args.datasets / "starloc", args.run, kinds=["uwb"])
    heard = sorted({r.anchor_id for r in rec.ranges} & set(rec.anchors.ids.tolist()))
    wins = node_windows(rec, np.array(heard))
    step = max(1, len(wins) // args.max_windows)
    rows = []
    for stamp, wid, _, _ in wins[::step]:
        x = rec.gt_tag_position_at(stamp)
        if x is None:
            continue
        A, known = rec.anchors.lookup(np.asarray(wid))
        A = np.asarray(A, float)[known]
        if len(A) < 4:
            continue
        semi, semi_off, z_std = fisher_semi_axes(A, np.asarray(x, float), args.sigma)
        dchi2, dist = mirror_dchi2(A, np.asarray(x, float), args.sigma)
        rows.append((np.asarray(x, float), len(A), semi, semi_off, z_std, dchi2, dist))
    if not rows:
        print(f"range_geometry_study: no window with truth and >= 4 anchors in {args.run}")
        return 1
    pts = np.asarray(rec.anchors.points, float)[np.isin(rec.anchors.ids, heard)]
    c = pts.mean(axis=0)
    plane_rms = float(np.linalg.svd(pts - c)[1][-1] / math.sqrt(len(pts)))
    extra = np.array([c[0] + args.extra_xy[0], c[1] + args.extra_xy[1], c[2] + args.extra_dz])
    truth = [r[0] for r in rows]
    col = np.array([r[1:] for r in rows], float)
    doc = {
        "command": "tools/range_geometry_study.py " + " ".join(argv or sys.argv[1:]),
        "run": args.run,
        "windows": len(rows),
        "anchors_heard": heard,
        "anchor_heights_m": np.round(pts[:, 2], 3).tolist(),
        "anchor_plane_rms_m": plane_rms,
        "tag_height_range_m": [float(min(t[2] for t in truth)), float(max(t[2] for t in truth))],
        "sigma_m": args.sigma,
        "median_semi_axis_99_m": float(np.median(col[:, 1])),
        "median_semi_axis_99_offset_free_m": float(np.median(col[:, 2])),
        "median_z_std_m": float(np.median(col[:, 3])),
        "percent_semi_axis_over_1m": _percent(col[:, 1] > 1.0),
        "percent_offset_free_semi_axis_over_1m": _percent(col[:, 2] > 1.0),
        "percent_mirror_within_dchi2_9": _percent(col[:, 4] < MIRROR_DCHI2),
        "median_mirror_dchi2": float(np.median(col[:, 4])),
        "median_mirror_distance_m": float(np.median(col[:, 5])),
        "simulated_run_anchors": simulated_trust(pts, truth, args.sigma, args.seed),
        "extra_anchor": np.round(extra, 3).tolist(),
        "simulated_with_extra_anchor": simulated_trust(
            np.vstack([pts, extra]), truth, args.sigma, args.seed
        ),
    }
    semi, semi_off, z_std = zip(
        *(fisher_semi_axes(np.vstack([pts, extra]), t, args.sigma) for t in truth)
    )
    doc["extra_median_semi_axis_99_m"] = float(np.median(semi))
    doc["extra_median_semi_axis_99_offset_free_m"] = float(np.median(semi_off))
    text = json.dumps(doc, indent=1)
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
