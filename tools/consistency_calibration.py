#!/usr/bin/env python3
"""Calibration of the stereo consistency test and covariance on simulation (docs/trust.md).

Paper 001 table II camera (b 0.24 m, f 484.5 px, sigma_u 6.32 / sigma_v 11.45 px), pixels drawn
from the model (eq 38), landmarks 2-30 m away in depth bins. Per bin: the false-alarm rate of
``consistent`` (pixel-space test, 4N - 6 dof) at levels 0.99 and 0.999 next to that of the
triangulated-point test (3N - 6 dof, ``consistency.wahba_chi2``), and the Monte Carlo / published
variance ratio: mean of ``e^T Sigma^-1 e / 6`` over the trials (e: pose error in the covariance's
chart) and, per position axis, the Monte Carlo variance over the mean published variance.

Usage: ``tools/consistency_calibration.py [--trials 400] [--landmarks 12] [--seed 0]
[--out tools/results/consistency_calibration.json]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from autotight_ros.estimators import StereoLocalizer
from autotight_ros.estimators.consistency import chi2_bound, wahba_chi2, wahba_dof
from autotight_ros.estimators.pixel_consistency import chart_difference
from autotight_ros.geometry.so3 import exp_so3
from autotight_ros.geometry.stereo import project
from autotight_ros.problems.wahba import PAPER_TABLE_II_CAMERA as CAM
from autotight_ros.types import PointMap, Pose

BINS = ((2.0, 5.0), (5.0, 10.0), (10.0, 20.0), (20.0, 30.0))
LEVELS = (0.99, 0.999)


def run_bin(z0: float, z1: float, trials: int, n: int, rng, estimator=None) -> tuple[dict, object]:
    sig = np.array([CAM.sigma_u, CAM.sigma_v, CAM.sigma_u, CAM.sigma_v])
    fa_new = {lv: 0 for lv in LEVELS}
    fa_old = {lv: 0 for lv in LEVELS}
    nees, errs, pub, trusted_rows = [], [], [], []
    n_pose = n_cert = n_trusted = n_lr = n_far = 0
    for _ in range(trials):
        C = exp_so3(rng.normal(size=3) * 0.5)
        t = rng.normal(size=3)
        z = rng.uniform(z0, z1, n)
        p_cam = np.column_stack([rng.uniform(-0.4, 0.4, n) * z, rng.uniform(-0.3, 0.3, n) * z, z])
        world = (p_cam + t) @ C
        px = project(CAM, p_cam) + rng.normal(size=(n, 4)) * sig
        ids = np.arange(n)
        loc = StereoLocalizer(CAM, PointMap(ids, world), estimator=estimator)
        estimator = loc.estimator
        e = loc.localize(ids, px)
        if not e.ok or e.pose is None:
            continue
        n_pose += 1
        n_cert += bool(e.certified)
        n_trusted += bool(e.trusted)
        n_lr += not (e.pixel_lr <= chi2_bound(6, 0.999))
        meas = loc.measurements(ids, px)[0]
        old = wahba_chi2(meas, e.pose.C, e.pose.t)
        for lv in LEVELS:
            fa_new[lv] += not (e.chi2 <= chi2_bound(e.chi2_dof, lv))
            fa_old[lv] += not (old <= chi2_bound(wahba_dof(len(meas)), lv))
        err = chart_difference(Pose(C, t), e.pose)
        if e.covariance is not None:
            m2 = float(err @ np.linalg.solve(e.covariance, err))
            nees.append(m2)
            errs.append(err[:3])
            pub.append(np.diag(e.covariance)[:3])
            if e.trusted:
                trusted_rows.append((m2, err[:3], np.diag(e.covariance)[:3]))
                pm2 = float(err[:3] @ np.linalg.solve(e.covariance[:3, :3], err[:3]))
                n_far += bool(pm2 > 25.0)
    errs_a, pub_a = np.array(errs), np.array(pub)
    tr_e = np.array([r[1] for r in trusted_rows]).reshape(-1, 3)
    tr_p = np.array([r[2] for r in trusted_rows]).reshape(-1, 3)
    out = {
        "depth_m": [z0, z1],
        "trials": trials,
        "poses": n_pose,
        "certified": n_cert,
        "trusted": n_trusted,
        "false_alarm_pixel": {str(lv): fa_new[lv] / max(n_pose, 1) for lv in LEVELS},
        "false_alarm_triangulated": {str(lv): fa_old[lv] / max(n_pose, 1) for lv in LEVELS},
        "nees_over_6": float(np.mean(nees) / 6.0) if nees else None,
        "position_variance_ratio_xyz": (np.var(errs_a, axis=0) / np.mean(pub_a, axis=0)).tolist()
        if len(errs) > 2
        else None,
        "pixel_lr_refused": n_lr,
        "trusted_fraction": n_trusted / max(n_pose, 1),
        "trusted_nees_over_6": float(np.mean([r[0] for r in trusted_rows]) / 6.0)
        if trusted_rows
        else None,
        "trusted_position_variance_ratio_xyz": (
            np.var(tr_e, axis=0) / np.mean(tr_p, axis=0)
        ).tolist()
        if len(tr_e) > 2
        else None,
        "trusted_position_more_than_5_sigma": n_far,
        # per trial e_i^2 / Sigma_ii (chi-square(1) each under the model): the variance ratio that
        # does not mix frames of different geometry
        "trusted_normalised_squared_error_xyz": np.mean(tr_e**2 / tr_p, axis=0).tolist()
        if len(tr_e)
        else None,
    }
    return out, estimator


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=400)
    ap.add_argument("--landmarks", type=int, default=12)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).resolve().parent / "results" / "consistency_calibration.json",
    )
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    t0 = time.time()
    rows, est = [], None
    for z0, z1 in BINS:
        row, est = run_bin(z0, z1, args.trials, args.landmarks, rng, est)
        rows.append(row)
        print(json.dumps(row), flush=True)
    doc = {
        "command": "tools/consistency_calibration.py " + " ".join(argv or sys.argv[1:]),
        "camera": "paper 001 table II",
        "landmarks": args.landmarks,
        "seed": args.seed,
        "levels": list(LEVELS),
        "bins": rows,
        "seconds": time.time() - t0,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
