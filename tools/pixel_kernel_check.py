#!/usr/bin/env python3
"""Compiled pixel-space fit against the numpy iteration it replaced, on simulated frames and on
STAR-loc frames; writes JSON (docs/trust.md, "Cost").

Per frame: the certified pose of ``StereoLocalizer`` is the start; ``pixel_consistency.refine``
(compiled, ``kernels/pixel_refine.py``) and the numpy transcription (``test/numpy_oracles.py``
``pixel_refine``, the pre-kernel iteration) fit the same landmarks. Reported: decisions of the
chi-square test at the consistency level that differ, the largest statistic difference, time per
fit (median / p90; ``trust_step``: the fit as the trust decision runs it, with the restart, the
planar twin and the covariance widening), and how many trusted decisions the pixel
likelihood-ratio rule changed
(``trusted`` of the estimator against ``certified and consistent``).

Usage: ``tools/pixel_kernel_check.py [--trials 100] [--runs loop-3d_s1 eight_s3]
[--max-frames 150] [--out tools/results/pixel_kernel_check.json]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))

import numpy_oracles as oracle  # noqa: E402  (test-only numpy transcription)

from autotight_ros.datasets import starloc  # noqa: E402
from autotight_ros.estimators import EstimatorConfig, StereoLocalizer  # noqa: E402
from autotight_ros.estimators import pixel_consistency as pc  # noqa: E402
from autotight_ros.estimators.consistency import chi2_bound  # noqa: E402
from autotight_ros.geometry.so3 import exp_so3  # noqa: E402
from autotight_ros.geometry.stereo import project  # noqa: E402
from autotight_ros.problems.wahba import PAPER_TABLE_II_CAMERA as CAM  # noqa: E402
from autotight_ros.types import PointMap  # noqa: E402

LEVEL = EstimatorConfig().consistency_level


def _compare(camera, loc, ids, px, acc: dict) -> None:
    e = loc.localize(ids, px)
    if not (e.ok and e.pose is not None and e.certified):
        return
    lm, known = loc.map.lookup(np.asarray(ids))
    use = known & np.all(np.isfinite(px), axis=1)
    if use.sum() < 2:
        return
    m, p = lm[use], np.asarray(px, dtype=float)[use]
    t0 = time.perf_counter()
    k = pc.refine(camera, m, p, e.pose)
    t1 = time.perf_counter()
    o = oracle.pixel_refine(camera, pc.pixel_information(camera), m, p, e.pose.C, e.pose.position)
    t2 = time.perf_counter()
    bound = chi2_bound(4 * len(m) - 6, LEVEL)
    t3 = time.perf_counter()
    pc.refine(camera, m, p, e.pose, restart_above=bound, delta=chi2_bound(6, LEVEL))
    acc["trust_step_s"].append(time.perf_counter() - t3)
    acc["fits"] += 1
    acc["kernel_s"].append(t1 - t0)
    acc["numpy_s"].append(t2 - t1)
    if k.restarted:  # the numpy iteration has no restart: a start behind the camera
        acc["restarted_from_the_disparity_free_start"] += 1
        return
    if k.pose is None or o[6] != 0:
        acc["decision_differs"] += (k.pose is None) != (o[6] != 0)
        return
    acc["decision_differs"] += (k.chi2 <= bound) != (o[2] <= bound)
    acc["max_rel_chi2_diff"] = max(acc["max_rel_chi2_diff"], abs(k.chi2 - o[2]) / max(o[2], 1.0))
    acc["certified_and_consistent"] += bool(e.consistent)
    acc["trusted"] += bool(e.trusted)
    acc["refused_by_pixel_lr"] += bool(e.consistent and not e.pixel_lr <= chi2_bound(6, LEVEL))


def _new_acc() -> dict:
    return {
        "fits": 0,
        "decision_differs": 0,
        "restarted_from_the_disparity_free_start": 0,
        "max_rel_chi2_diff": 0.0,
        "certified_and_consistent": 0,
        "trusted": 0,
        "refused_by_pixel_lr": 0,
        "kernel_s": [],
        "numpy_s": [],
        "trust_step_s": [],
    }


def _finish(acc: dict) -> dict:
    for key in ("kernel_s", "numpy_s", "trust_step_s"):
        t = np.asarray(acc.pop(key)[1:]) * 1e3  # the first call may compile
        acc[key[:-2] + "_ms_median"] = float(np.median(t)) if len(t) else None
        acc[key[:-2] + "_ms_p90"] = float(np.percentile(t, 90)) if len(t) else None
    return acc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--runs", nargs="*", default=["loop-3d_s1", "eight_s3"])
    ap.add_argument("--max-frames", type=int, default=150)
    ap.add_argument("--datasets", type=Path, default=ROOT.parent / "shared" / "datasets")
    ap.add_argument(
        "--out", type=Path, default=ROOT / "tools" / "results" / "pixel_kernel_check.json"
    )
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    sig = np.array([CAM.sigma_u, CAM.sigma_v, CAM.sigma_u, CAM.sigma_v])
    out: dict = {"command": "tools/pixel_kernel_check.py " + " ".join(argv or sys.argv[1:])}
    sim, est = {}, None
    for z0, z1 in ((2.0, 5.0), (5.0, 10.0), (10.0, 20.0), (20.0, 30.0)):
        acc = _new_acc()
        for _ in range(args.trials):
            C, t, n = exp_so3(rng.normal(size=3) * 0.5), rng.normal(size=3), 12
            z = rng.uniform(z0, z1, n)
            p_cam = np.column_stack(
                [rng.uniform(-0.4, 0.4, n) * z, rng.uniform(-0.3, 0.3, n) * z, z]
            )
            ids = np.arange(n)
            loc = StereoLocalizer(CAM, PointMap(ids, (p_cam + t) @ C), estimator=est)
            est = loc.estimator
            _compare(CAM, loc, ids, project(CAM, p_cam) + rng.normal(size=(n, 4)) * sig, acc)
        sim[f"{z0:g}-{z1:g} m"] = _finish(acc)
        print(f"{z0:g}-{z1:g} m", json.dumps(sim[f"{z0:g}-{z1:g} m"]), flush=True)
    out["simulated_table_ii"] = sim
    real = {}
    root = args.datasets / "starloc"
    if root.is_dir():
        for name in args.runs:
            run = starloc.load_run(root, name)
            loc = StereoLocalizer(run.camera, run.landmarks, EstimatorConfig())
            acc = _new_acc()
            for k, (_, ids, px, _) in enumerate(run.stereo_frames()):
                if k >= args.max_frames:
                    break
                _compare(run.camera, loc, ids, np.asarray(px, dtype=float), acc)
            real[f"starloc/{name}"] = _finish(acc)
            print(name, json.dumps(real[f"starloc/{name}"]), flush=True)
    out["starloc"] = real
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
