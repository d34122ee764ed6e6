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

``--floor`` also times, each in a compiled loop (no Python between calls), the arithmetic one
pose of this route cannot avoid: one IPM iteration's primitives on the bench problem (the Schur
complement, its Cholesky factorisation, one factorisation of the 10x10 block), one 13x13
``eigvalsh`` (the SVR and the judge's bound each need one) and a compiled no-op called with the
compiled SDP call's 24 arguments (numba's dispatch floor).

``--bench`` runs the ``make bench`` case ``wahba_latency_ms`` for ``ours_sdp`` and the two
``cvxpy_rebuild`` forms only (same instances, plan and interleaved rounds,
``benchmarks.solver_cases``) and prints the goal's ratio as ``benchmarks.report`` computes it.

``--ab COMMIT`` times this tree's compiled SDP call and whole ``sdp`` pose against COMMIT's
(``benchmarks.profile_ours``'s reference package, own kernel cache), interleaved call by call in
this process on the same costs, and checks that both calls return the same numbers bitwise.

``--cpu`` times every stage with the process's CPU time instead of the wall clock (on a shared,
loaded machine the wall clock also counts the time other processes held the core).

Usage: ``tools/sdp_stages.py [--rounds 20] [--landmarks 20] [--floor] [--bench] [--cpu]
[--ab COMMIT [--ab-dir DIR]]``.
"""

from __future__ import annotations

import argparse
import functools
import math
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
CLOCK = time.perf_counter  # ``--cpu``: time.process_time (this process's CPU time)


ORIGINALS: list[tuple[Any, str, Any]] = []


def _timed(owner: Any, name: str, label: str, static: bool = False) -> None:
    fn = getattr(owner, name)
    ORIGINALS.append((owner, name, owner.__dict__[name]))

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = CLOCK()
        out = fn(*args, **kwargs)
        TIMES.setdefault(label, []).append((CLOCK() - t0) * 1e3)
        return out

    setattr(owner, name, staticmethod(wrapper) if static else wrapper)


def _loop_ms(fn: Any, *args: Any, reps: int = 2000) -> float:
    """Best of 5 of ``fn(reps, *args)`` (a compiled loop) per repetition, in ms."""
    fn(1, *args)
    best = math.inf
    for _ in range(5):
        t0 = CLOCK()
        fn(reps, *args)
        best = min(best, CLOCK() - t0)
    return best / reps * 1e3


def floor_report(Qs: list[np.ndarray], fused: tuple) -> list[str]:
    """The route's unavoidable arithmetic, each primitive in a compiled loop (``--floor``)."""
    from numba import njit

    from autotight_ros.kernels import sdp_ipm
    from autotight_ros.kernels.small import cholesky_into

    ptr, ri, ci, vv = fused[3], fused[4], fused[5], fused[6]
    out = fast.sdp_post.solve_and_assemble(Qs[0], *fused)
    X = np.ascontiguousarray(out[4][np.ix_(fused[1], fused[1])])
    n, m = X.shape[0], ptr.shape[0] - 1
    S = X + 1e-3 * np.eye(n)  # a positive definite S of the scale of the iterates
    Sinv = np.linalg.inv(S)

    @njit
    def schur(reps, X, Sinv):  # type: ignore[no-untyped-def]
        Z, P, M = np.empty((m * n, n)), np.empty((m * n, n)), np.empty((m, m))
        for _ in range(reps):
            sdp_ipm._schur_into(ptr, ri, ci, vv, X, Sinv, Z, P, M)
        return M

    @njit
    def chol(reps, A):  # type: ignore[no-untyped-def]
        L = np.zeros_like(A)
        for _ in range(reps):
            cholesky_into(A, L)
        return L

    @njit
    def eig(reps, A):  # type: ignore[no-untyped-def]
        s = 0.0
        for _ in range(reps):
            s += np.linalg.eigvalsh(A)[0]
        return s

    @njit
    def noop(*args):  # type: ignore[no-untyped-def]
        return 0

    M = schur(1, X, Sinv)
    noop(Qs[0], *fused)
    H = out[5] / np.linalg.norm(out[5])
    t0 = CLOCK()
    for _ in range(2000):
        noop(Qs[0], *fused)
    dispatch = (CLOCK() - t0) / 2000 * 1e3
    return [
        f"floor (compiled loops, m = {m} constraints, block n = {n}):",
        f"  Schur complement (m x m)                 {_loop_ms(schur, X, Sinv) * 1e3:.2f} us",
        f"  Cholesky of the Schur complement         {_loop_ms(chol, M) * 1e3:.2f} us",
        f"  Cholesky of one {n}x{n} block (x per step) {_loop_ms(chol, S) * 1e3:.2f} us",
        f"  eigvalsh {H.shape[0]}x{H.shape[0]} (SVR; the judge's bound)   "
        f"{_loop_ms(eig, H) * 1e3:.2f} us",
        f"  numba dispatch, 25 arguments            {dispatch * 1e3:.2f} us",
    ]


def ab_report(commit: str, where: str, Qs: list[np.ndarray], fused: tuple, meas: list) -> str:
    """This tree's compiled SDP call and ``sdp`` pose against ``commit``'s, interleaved."""
    import importlib

    from benchmarks.profile_ours import _reference_package

    for owner, name, original in reversed(ORIGINALS):  # no stage timers in the A/B
        setattr(owner, name, original)

    sys.path.insert(0, _reference_package(commit, where))
    ref_post = importlib.import_module("autotight_ros_ref.kernels.sdp_post")
    ref_est = importlib.import_module("autotight_ros_ref.estimators")
    cur_kernel = fast.sdp_post.solve_and_assemble
    same = 0
    for Q in Qs:
        a, b = cur_kernel(Q, *fused), ref_post.solve_and_assemble(Q, *fused)
        same += all(np.array_equal(u, v) for u, v in zip(a, b))
    calls: dict[str, list[float]] = {"cur": [], "ref": []}
    poses: dict[str, list[float]] = {"cur": [], "ref": []}
    ests = {
        "cur": WahbaEstimator(EstimatorConfig(strategy=Strategy.SDP)),
        "ref": ref_est.WahbaEstimator(ref_est.EstimatorConfig(strategy="sdp")),
    }
    kernels = {"cur": cur_kernel, "ref": ref_post.solve_and_assemble}
    for m in meas:
        ests["ref"].estimate(m)
    for k in range(3):
        for i, Q in enumerate(Qs):
            for tree in ("cur", "ref") if (i + k) % 2 else ("ref", "cur"):
                t0 = CLOCK()
                kernels[tree](Q, *fused)
                calls[tree].append((CLOCK() - t0) * 1e3)
        for i, m in enumerate(meas):
            for tree in ("cur", "ref") if (i + k) % 2 else ("ref", "cur"):
                t0 = CLOCK()
                ests[tree].estimate(m)
                poses[tree].append((CLOCK() - t0) * 1e3)
    c1, r1 = float(np.median(calls["cur"])), float(np.median(calls["ref"]))
    c2, r2 = float(np.median(poses["cur"])), float(np.median(poses["ref"]))
    return (
        f"A/B against {commit}, interleaved: compiled SDP call p50 {c1:.4f} ms now, {r1:.4f} ms "
        f"at {commit} ({c1 / r1:.3f}x; {same} of {len(Qs)} outputs bitwise the same); "
        f"sdp pose p50 {c2:.4f} / {r2:.4f} ms ({c2 / r2:.3f}x)"
    )


def bench_ratio() -> str:
    """``make bench``'s ``wahba_latency_ms`` case for ``ours_sdp`` and ``cvxpy_rebuild`` only."""
    from benchmarks import peers_wahba
    from benchmarks.cases import measure_all, pose_error
    from benchmarks.config import WAHBA_LANDMARKS, SuiteConfig
    from benchmarks.ours import make_ours_wahba
    from benchmarks.solver_cases import with_fastest_forms

    cfg = SuiteConfig()
    insts = stereo_instances(cfg.seed, cfg.wahba_instances, WAHBA_LANDMARKS)
    factories = {
        "ours_sdp": lambda: make_ours_wahba("sdp"),
        "cvxpy_rebuild_primal": lambda: peers_wahba.make_cvxpy_rebuild("primal"),
        "cvxpy_rebuild_dual": lambda: peers_wahba.make_cvxpy_rebuild("dual"),
    }
    res = with_fastest_forms(
        measure_all(factories, insts, cfg.wahba_plan, pose_error, lambda _: None),
        {"cvxpy_rebuild": ("cvxpy_rebuild_primal", "cvxpy_rebuild_dual")},
    )
    ours, cvx = res["ours_sdp"]["p50"], res["cvxpy_rebuild"]["p50"]
    return (
        f"make bench case wahba_latency_ms ({WAHBA_LANDMARKS} landmarks): ours_sdp p50 "
        f"{ours:.3f} ms, cvxpy_rebuild ({res['cvxpy_rebuild']['form']}) p50 {cvx:.3f} ms: "
        f"ratio {cvx / ours:.2f}x (goal 30x: ours_sdp <= {cvx / 30:.3f} ms)"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--landmarks", type=int, default=20)
    ap.add_argument("--floor", action="store_true", help="also time the arithmetic floor")
    ap.add_argument("--bench", action="store_true", help="also the make-bench cvxpy ratio")
    ap.add_argument(
        "--cpu", action="store_true", help="time with process CPU time (a loaded machine)"
    )
    ap.add_argument("--ab", metavar="COMMIT", default=None, help="also A/B against COMMIT")
    ap.add_argument("--ab-dir", default="/tmp/autotight_ab", help="where COMMIT's package lives")
    args = ap.parse_args(argv)
    global CLOCK
    if args.cpu:
        CLOCK = time.process_time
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
            t0 = CLOCK()
            e = est.estimate(inst.meas)
            total.append((CLOCK() - t0) * 1e3)
            assert e.certified
    zero = fused[:-1] + (0,)
    k_full, k_zero = [], []
    for Q in Qs[:200]:
        t0 = CLOCK()
        out = kernel(Q, *fused)
        t1 = CLOCK()
        kernel(Q, *zero)
        k_full.append((t1 - t0) * 1e3)
        k_zero.append((CLOCK() - t1) * 1e3)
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
    if args.floor:
        print("\n".join(floor_report(Qs, fused)))
    if args.ab:
        print(ab_report(args.ab, args.ab_dir, Qs[:200], fused, [i.meas for i in insts]))
    if args.bench:
        print(bench_ratio())
    print(f"load average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
