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

Instances: :mod:`autotight_ros.sim.soundness_cases`. CLI: ``tools/soundness_at_scale.py --n 10000 --out
soundness.json [--workers 2] [--seed 0]``.
"""
from __future__ import annotations

import multiprocessing as mp
import sys
import time
from collections import Counter
from typing import Optional

import numpy as np

from autotight_ros.estimators import EstimatorConfig, RangeOnlyEstimator, WahbaEstimator
from autotight_ros.geometry.so3 import random_rotation, rotation_angle_between
from autotight_ros.local.range_gn import gauss_newton_range, linear_trilateration
from autotight_ros.local.wahba_gn import gauss_newton_se3, svd_closed_form
from autotight_ros.problems import range_only, wahba
from autotight_ros.sdp.settings import TightnessThresholds
from autotight_ros.sim.soundness_cases import Case, make_case
from autotight_ros.types import InvalidMeasurement, Pose, RangeMeasurements, WahbaMeasurements

N_RANDOM_STARTS = 8
#: absolute part of the comparison tolerance, relative to 1 + |f| (float round-off of the costs)
ABS_TOL = 1e-9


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
