#!/usr/bin/env python3
"""Certificate soundness at scale: no certified estimate may cost more than the global optimum.

For each random problem (matrix-weighted Wahba, paper 001 Problem 18; range-only, paper 000 eq 26)
three estimators are run from the case's (often deliberately bad) initial guess:

- ``local``: Gauss-Newton from the bad start + certificate, no SDP fallback (tests the
  certificate of paper 000 eq 9 on genuine local minima);
- ``fallback``: the node default (``local_certify`` with SDP fallback);
- ``sdp``: solve the relaxation, round, certify by SVR/RDG.

The reference optimum ``f_ref`` is the lowest cost found by anything: every estimator's candidate
and Gauss-Newton from many starts (ground truth, closed form, random rotations / positions). The
costs are re-evaluated here from the returned pose with the problem's own cost function, not read
from the estimator. ``f_ref`` is an upper bound on the true optimum, so a certified cost above
``f_ref`` by more than the tolerance is certainly a false certificate. The tolerance is the one the
certificate itself promises: ``rdg_max * |f_ref| + 1e-9 (1 + |f_ref|)`` (RDG definition,
paper 000 IV-C, plus float round-off).

Usage: ``tools/soundness_at_scale.py --n 10000 --out soundness.json [--workers 2] [--seed 0]``.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from autotight_ros.estimators import EstimatorConfig, RangeOnlyEstimator, WahbaEstimator  # noqa: E402
from autotight_ros.geometry.so3 import exp_so3, random_rotation, rotation_angle_between  # noqa: E402
from autotight_ros.geometry.stereo import project, triangulate  # noqa: E402
from autotight_ros.local.range_gn import gauss_newton_range, linear_trilateration  # noqa: E402
from autotight_ros.local.wahba_gn import gauss_newton_se3, svd_closed_form  # noqa: E402
from autotight_ros.problems import range_only, wahba  # noqa: E402
from autotight_ros.sdp.settings import TightnessThresholds  # noqa: E402
from autotight_ros.types import (InvalidMeasurement, Pose, RangeMeasurements,  # noqa: E402
                                 WahbaMeasurements)

N_RANDOM_STARTS = 8
#: absolute part of the comparison tolerance, relative to 1 + |f| (float round-off of the costs)
ABS_TOL = 1e-9


@dataclass
class Case:
    problem: str                   # "wahba" | "range"
    kind: str                      # how the instance and its start were made
    meas: object
    init: object                   # bad initial guess given to the estimators (None: default)
    starts: list = field(default_factory=list)   # extra local starts for the reference optimum
    lifting: str = "z"


# ----------------------------------------------------------------------------- Wahba cases
def _stereo_measurements(rng, pose: Pose, p_cam: np.ndarray, noise: float) -> Optional[WahbaMeasurements]:
    """Pixels of camera points (eq 38) + noise, triangulated (eqs 39-44); None if any is invalid."""
    camera = wahba.PAPER_TABLE_II_CAMERA
    pixels = project(camera, p_cam) + noise * rng.normal(size=(len(p_cam), 4)) * np.array(
        [camera.sigma_u, camera.sigma_v, camera.sigma_u, camera.sigma_v])
    tri = triangulate(camera, pixels)
    if not np.all(tri.valid):
        return None
    landmarks = (p_cam + pose.t) @ pose.C
    return WahbaMeasurements(landmarks=landmarks, points=tri.points,
                             weights=np.linalg.inv(tri.covariances), ids=np.arange(len(p_cam)))


def _random_pose(rng) -> Pose:
    return Pose.from_world(random_rotation(rng), rng.uniform(-2, 2, size=3))


def _turned(pose: Pose, axis: np.ndarray, angle: float = np.pi) -> Pose:
    R = exp_so3(angle * axis / np.linalg.norm(axis))
    return Pose(C=R @ pose.C, t=R @ pose.t)


def wahba_case(rng, index: int) -> Case:
    kinds = ("local_minimum", "random_init", "mirrored_init", "default_init", "coplanar",
             "anisotropic")
    kind = kinds[index % len(kinds)]
    if kind == "local_minimum":
        meas, bad = wahba.local_minimum_instance(int(rng.integers(1 << 30)))
        return Case("wahba", kind, meas, bad)
    gt = _random_pose(rng)
    n = int(rng.integers(4, 21))
    for _ in range(20):
        if kind == "anisotropic":
            _, meas = wahba.simulate_aligned(rng, noise_std=float(rng.uniform(0.01, 0.3)),
                                             anisotropicity=float(rng.uniform(1, 50)),
                                             n_landmarks=n, pose=gt)
            break
        p_cam = np.array([0.0, 0.0, rng.uniform(1.5, 6.0)]) + rng.uniform(-0.5, 0.5, size=(n, 3)) \
            * rng.uniform(0.5, 3.0)
        if kind == "coplanar":   # landmarks on (or within 1 mm of) a tilted plane
            normal = rng.normal(size=3)
            normal /= np.linalg.norm(normal)
            p_cam -= np.outer((p_cam - p_cam.mean(0)) @ normal, normal)
            p_cam += rng.uniform(0, 1e-3) * rng.normal(size=p_cam.shape)
        if np.any(p_cam[:, 2] < 0.5):
            continue
        meas = _stereo_measurements(rng, gt, p_cam, float(rng.uniform(0.1, 5.0)))
        if meas is not None:
            break
    else:
        raise RuntimeError("could not draw a valid stereo instance")
    init = {"random_init": lambda: _random_pose(rng),
            "mirrored_init": lambda: _turned(gt, rng.normal(size=3)),
            "default_init": lambda: None,
            "coplanar": lambda: _turned(gt, rng.normal(size=3), float(rng.uniform(0, np.pi))),
            "anisotropic": lambda: _random_pose(rng)}[kind]()
    return Case("wahba", kind, meas, init, starts=[gt])


def wahba_reference(meas: WahbaMeasurements, case: Case, rng) -> tuple[float, Pose]:
    """Lowest cost of Gauss-Newton from ground truth, closed form, bad init and random rotations."""
    starts = [p for p in case.starts if p is not None] + [svd_closed_form(meas)]
    if case.init is not None:
        starts.append(case.init)
    for _ in range(N_RANDOM_STARTS):
        C = random_rotation(rng)
        # translation that aligns the centroids under C: t = C mbar - pbar (residual zero mean)
        t = C @ meas.landmarks.mean(0) - meas.points.mean(0)
        starts.append(Pose(C=C, t=t))
    best = (np.inf, None)
    for s in starts:
        res = gauss_newton_se3(meas, init=s, max_iter=200)
        f = wahba.cost(meas, res.pose)
        if f < best[0]:
            best = (f, res.pose)
    return best


# ----------------------------------------------------------------------------- range cases
def range_case(rng, index: int) -> Case:
    kinds = ("local_minimum", "random_init", "mirrored_init", "default_init", "few_anchors")
    kind = kinds[index % len(kinds)]
    lifting = "y" if (index // len(kinds)) % 2 else "z"
    if kind == "local_minimum":
        meas, bad = range_only.local_minimum_instance(int(rng.integers(1 << 30)))
        return Case("range", kind, meas, bad, lifting=lifting)
    n = 4 if kind == "few_anchors" else int(rng.integers(4, 13))
    box = float(rng.uniform(2, 30))
    anchors = rng.uniform(0, box, size=(n, 3))
    if kind == "mirrored_init":   # near-coplanar anchors, start mirrored through their plane
        anchors[:, 2] = rng.uniform(-0.05, 0.05, size=n) * box
    theta = rng.uniform(0.2 * box, 0.8 * box, size=3)
    noise = float(rng.choice([0.0, 0.01, 0.1, 0.5])) * box / 10
    ranges = np.abs(np.linalg.norm(anchors - theta, axis=1) + noise * rng.normal(size=n))
    meas = RangeMeasurements(anchors=anchors, ranges=ranges, ids=np.arange(n))
    mirror = theta.copy()
    mirror[2] = 2 * anchors[:, 2].mean() - theta[2]
    init = {"random_init": lambda: rng.uniform(-box, 2 * box, size=3),
            "mirrored_init": lambda: mirror,
            "default_init": lambda: None,
            "few_anchors": lambda: rng.uniform(-box, 2 * box, size=3)}[kind]()
    return Case("range", kind, meas, init, starts=[theta, mirror], lifting=lifting)


def range_reference(meas: RangeMeasurements, case: Case, rng) -> tuple[float, np.ndarray]:
    a = meas.anchors
    lo, hi = a.min(0), a.max(0)
    span = np.maximum(hi - lo, 1.0)
    starts = list(case.starts) + [linear_trilateration(meas)]
    if case.init is not None:
        starts.append(case.init)
    starts += [rng.uniform(lo - span, hi + span) for _ in range(N_RANDOM_STARTS)]
    best = (np.inf, None)
    for s in starts:
        try:
            res = gauss_newton_range(meas, init=np.asarray(s, dtype=float))
        except (InvalidMeasurement, np.linalg.LinAlgError):
            continue
        f = range_only.range_cost(meas, res.position)
        if f < best[0]:
            best = (f, res.position)
    return best


# ----------------------------------------------------------------------------- checking
class Checker:
    """The three estimators of each problem family, built once per process."""

    def __init__(self, thresholds: Optional[TightnessThresholds] = None):
        """``thresholds``: the certificate thresholds under test (default: the shipped ones)."""
        self.thresholds = thresholds or TightnessThresholds()
        thr = dict(thresholds=self.thresholds)
        self.wahba = {
            "local": WahbaEstimator(EstimatorConfig(sdp_fallback=False, **thr)),
            "fallback": WahbaEstimator(EstimatorConfig(**thr)),
            "sdp": WahbaEstimator(EstimatorConfig(strategy="sdp", **thr)),
        }
        self.range = {}
        for lifting in ("z", "y"):
            base = dict(constraints="primary", range_lifting=lifting, **thr)
            self.range[lifting] = {
                "local": RangeOnlyEstimator(EstimatorConfig(sdp_fallback=False, **base)),
                "fallback": RangeOnlyEstimator(EstimatorConfig(**base)),
                "sdp": RangeOnlyEstimator(EstimatorConfig(strategy="sdp", **base)),
            }

    def tolerance(self, f: float) -> float:
        return _tolerance(f, self.thresholds.rdg_max)

    def check(self, case: Case, rng) -> dict:
        estimators = self.wahba if case.problem == "wahba" else self.range[case.lifting]
        outcomes, candidates = {}, {}
        for name, est in estimators.items():
            init = case.init if name != "sdp" else None
            e = est.estimate(case.meas, init=init)
            if case.problem == "wahba":
                f = wahba.cost(case.meas, e.pose) if e.pose is not None else np.nan
                theta = e.pose
            else:
                f = range_only.range_cost(case.meas, e.position) if e.position is not None else np.nan
                theta = e.position
            outcomes[name] = dict(status=e.status, certified=bool(e.certified), cost=float(f),
                                  reason=e.reason[:200])
            if np.isfinite(f):
                candidates[name] = (f, theta)
        ref_f, ref_theta = (wahba_reference if case.problem == "wahba" else range_reference)(
            case.meas, case, rng)
        ref_source = "local_starts"
        for name, (f, theta) in candidates.items():
            if f < ref_f:
                ref_f, ref_theta, ref_source = f, theta, name
        for name, o in outcomes.items():
            o["excess"] = o["cost"] - ref_f if np.isfinite(o["cost"]) else np.nan
            o["false"] = bool(o["certified"] and o["excess"] > self.tolerance(ref_f))
            o["far"] = bool(o["certified"] and name in candidates
                            and _distance(case.problem, candidates[name][1], ref_theta) > 1e-2)
        return dict(problem=case.problem, kind=case.kind, lifting=case.lifting, f_ref=float(ref_f),
                    ref_source=ref_source, outcomes=outcomes)


def _tolerance(f: float, rdg_max: float = TightnessThresholds().rdg_max) -> float:
    """How far above f_ref a certified cost may lie: the RDG promise plus float round-off."""
    return rdg_max * abs(f) + ABS_TOL * (1.0 + abs(f))


def _distance(problem: str, a, b) -> float:
    if problem == "wahba":
        return max(rotation_angle_between(a.C, b.C), float(np.linalg.norm(a.position - b.position)))
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)))


_CHECKER: Optional[Checker] = None


def make_case(seed: int, index: int) -> tuple[Case, np.random.Generator]:
    """Problem ``index`` of a run seeded ``seed``: even indices Wahba, odd range-only."""
    rng = np.random.default_rng([seed, index])
    case = wahba_case(rng, index // 2) if index % 2 == 0 else range_case(rng, index // 2)
    return case, rng


def run_one(args: tuple[int, int], checker: Optional[Checker] = None) -> dict:
    global _CHECKER
    if checker is None:
        if _CHECKER is None:
            _CHECKER = Checker()
        checker = _CHECKER
    seed, index = args
    case, rng = make_case(seed, index)
    out = checker.check(case, rng)
    out["index"] = index
    return out


# ----------------------------------------------------------------------------- summary
def summarize(results: list[dict], rdg_max: float = TightnessThresholds().rdg_max) -> dict:
    """Counts (certified, rejected, errors, false) per problem family and estimator."""
    summary: dict = {}
    worst: dict = {}
    for r in results:
        for name, o in r["outcomes"].items():
            key = f"{r['problem']}/{name}"
            c = summary.setdefault(key, Counter())
            c["checked"] += 1
            if o["certified"]:
                c["certified"] += 1
                frac = o["excess"] / _tolerance(r["f_ref"], rdg_max)
                worst[key] = max(worst.get(key, -np.inf), frac)
            elif o["status"] in ("not_certified",):
                c["rejected"] += 1
                if np.isfinite(o["excess"]) and o["excess"] <= _tolerance(r["f_ref"], rdg_max):
                    c["rejected_although_optimal"] += 1
            else:
                c[o["status"]] += 1
            c["false_certificates"] += int(o["false"])
            c["certified_far_from_reference"] += int(o["far"])
    kinds = Counter(f"{r['problem']}/{r['kind']}" for r in results)
    ref_sources = Counter(f"{r['problem']}/{r['ref_source']}" for r in results)
    total_false = sum(c["false_certificates"] for c in summary.values())
    return {
        "n_problems": len(results),
        "n_wahba": sum(r["problem"] == "wahba" for r in results),
        "n_range": sum(r["problem"] == "range" for r in results),
        "kinds": dict(sorted(kinds.items())),
        "reference_found_by": dict(sorted(ref_sources.items())),
        "counts": {k: dict(v) for k, v in sorted(summary.items())},
        "max_excess_of_certified_over_tolerance": {k: float(v) for k, v in sorted(worst.items())},
        "false_certificates": int(total_false),
        "tolerance": f"rdg_max * |f_ref| + {ABS_TOL:g} * (1 + |f_ref|), rdg_max = {rdg_max:g}",
    }


def run(n: int, seed: int = 0, workers: int = 1, progress: bool = False,
        checker: Optional[Checker] = None) -> tuple[dict, list[dict]]:
    """Check problems 0..n-1 (``checker`` only for ``workers == 1``); (summary, per-problem)."""
    jobs = [(seed, i) for i in range(n)]
    t0 = time.perf_counter()
    if checker is not None:
        results = _collect((run_one(j, checker) for j in jobs), n, progress)
    elif workers > 1:
        with mp.get_context("fork").Pool(workers) as pool:
            it = pool.imap_unordered(run_one, jobs, chunksize=16)
            results = _collect(it, n, progress)
    else:
        results = _collect(map(run_one, jobs), n, progress)
    results.sort(key=lambda r: r["index"])
    summary = summarize(results, (checker.thresholds if checker else TightnessThresholds()).rdg_max)
    summary.update(seed=seed, workers=workers, wall_s=round(time.perf_counter() - t0, 1))
    return summary, results


def _collect(it, n, progress) -> list[dict]:
    out = []
    for k, r in enumerate(it, 1):
        out.append(r)
        if progress and k % 500 == 0:
            print(f"{k}/{n} problems", file=sys.stderr, flush=True)
    return out


def main(argv: Optional[list[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=10000, help="number of problems (half Wahba, half range)")
    ap.add_argument("--out", type=Path, required=True, help="JSON file for the counts")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--details", type=Path, default=None,
                    help="optional JSON-lines file with every problem's outcomes")
    ap.add_argument("--failures", type=int, default=50,
                    help="how many false or far certificates to list in the JSON")
    args = ap.parse_args(argv)
    if args.n < 1:
        ap.error("--n must be >= 1")
    summary, results = run(args.n, args.seed, args.workers, progress=True)
    flagged = [r for r in results if any(o["false"] or o["far"] for o in r["outcomes"].values())]
    summary["flagged_examples"] = flagged[: args.failures]
    if args.details is not None:
        args.details.write_text("".join(json.dumps(r, default=float) + "\n" for r in results))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=2, default=float))
    print(json.dumps({k: summary[k] for k in ("n_problems", "false_certificates", "counts",
                                               "wall_s")}, indent=1))
    return 0 if summary["false_certificates"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
