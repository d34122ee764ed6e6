#!/usr/bin/env python3
"""Where a pose of the SDP route (``strategy="sdp"``, Wahba) spends its time, stage by stage.

Wraps (timers only, nothing else changes) the stages of ``WahbaEstimator.estimate`` on the
``make bench`` instances (20 landmarks): the data conditioning, ``FastSdpSolver.solve`` and in it
the one compiled call ``kernels.sdp_post.solve_and_assemble`` (conditioning, IPM, assembly), the
rank-one extraction to a pose (``theta_from_x``, SO(3) projection), its refinement, the sound
bound and radius of the SDP's multipliers (``Judge.sdp_bound``), the radius verdicts, the
covariance and the published cost. Prints the p50 of each per pose, the rest of the pose
(Python around the stages) and the interior-point method's own split: iterations per pose, the
compiled call with ``max_iter = 0`` (dispatch, conditioning, elimination, one residual) and the
cost of one iteration.

Usage: ``tools/sdp_stages.py [--rounds 20] [--landmarks 20]``.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import autotight_ros.estimators.core as core
import autotight_ros.estimators.wahba as wahba
from autotight_ros.estimators import EstimatorConfig, WahbaEstimator
from autotight_ros.sdp import fast, judge
from autotight_ros.types import Strategy
from benchmarks.instances import stereo_instances

TIMES: dict[str, list[float]] = {}


def _timed(owner: Any, name: str, label: str, static: bool = False) -> None:
    fn = getattr(owner, name)

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        TIMES.setdefault(label, []).append((time.perf_counter() - t0) * 1e3)
        return out

    setattr(owner, name, staticmethod(wrapper) if static else wrapper)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--landmarks", type=int, default=20)
    args = ap.parse_args(argv)
    est = WahbaEstimator(EstimatorConfig(strategy=Strategy.SDP))
    insts = stereo_instances(1, 20, args.landmarks)
    for inst in insts:
        est.estimate(inst.meas)
    assert est._core is not None
    solver = est._core.sdp
    fused = solver._fused
    assert fused is not None
    Qs: list[np.ndarray] = []
    kernel = fast.sdp_post.solve_and_assemble

    def record(Q: Any, time_limit_s: float | None = None) -> Any:
        Qs.append(np.array(Q, dtype=float))
        return fast.FastSdpSolver.solve(solver, Q, time_limit_s)

    stages = (
        (wahba, "_Conditioned", "conditioning (estimators/wahba.py)", False),
        (fast.FastSdpSolver, "solve", "FastSdpSolver.solve", False),
        (fast.sdp_post, "solve_and_assemble", "  compiled SDP call (kernels/sdp_post.py)", False),
        (wahba._WahbaAdapter, "theta_from_x", "theta_from_x (SO(3) projection)", False),
        (wahba._WahbaAdapter, "refine", "refine", False),
        (wahba._WahbaAdapter, "x_norm_sq_bound", "x_norm_sq_bound", False),
        (judge.Judge, "sdp_bound", "Judge.sdp_bound (bound + radius, sdp/judge.py)", False),
        (core, "radius_verdict", "radius_verdict (2 calls)", False),
        (wahba.WahbaEstimator, "_information", "covariance (_information)", True),
        (wahba._kro, "wahba_cost", "published cost (wahba_cost)", False),
    )
    for owner, name, label, static in stages:
        _timed(owner, name, label, static)
    total: list[float] = []
    iterations: list[int] = []
    est._core.sdp.solve = record  # type: ignore[method-assign]
    for _ in range(args.rounds):
        for inst in insts:
            t0 = time.perf_counter()
            e = est.estimate(inst.meas)
            total.append((time.perf_counter() - t0) * 1e3)
            assert e.certified
    zero = fused[:-1] + (0,)
    k_full, k_zero = [], []
    for Q in Qs[:200]:
        t0 = time.perf_counter()
        out = kernel(Q, *fused)
        t1 = time.perf_counter()
        kernel(Q, *zero)
        k_full.append((t1 - t0) * 1e3)
        k_zero.append((time.perf_counter() - t1) * 1e3)
        iterations.append(int(out[1]))
    n_poses = len(total)
    p50 = {k: float(np.median(v)) * len(v) / n_poses for k, v in TIMES.items()}
    pose = float(np.median(total))
    print(f"wahba / sdp, {args.landmarks} landmarks, {n_poses} poses: p50 {pose:.3f} ms per pose")
    listed = 0.0
    for label, ms in p50.items():
        print(f"  {label:50s} {ms:.4f} ms")
        if not label.startswith("  "):
            listed += ms
    print(f"  {'rest (Python around the stages)':50s} {pose - listed:.4f} ms")
    it = float(np.mean(iterations))
    kf, kz = float(np.median(k_full)), float(np.median(k_zero))
    print(
        f"IPM: {it:.2f} iterations per pose (min {min(iterations)}, max {max(iterations)}); "
        f"compiled call {kf:.4f} ms, with max_iter = 0 {kz:.4f} ms, "
        f"so {(kf - kz) / it * 1e3:.1f} us per iteration"
    )
    print(f"load average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
