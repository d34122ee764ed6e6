"""Where our estimators spend their time: ``python -m benchmarks.profile_ours [--case wahba|range]``.

Runs ``cProfile`` over repeated solves of the benchmark instances (20 landmarks / 8 anchors) and
prints the functions by cumulative time, plus how often each estimator path was taken
(``Estimate.method``) and the mean of each ``Estimate.timings`` stage.

``--floor`` (Wahba ``local_certify``) instead times, interleaved in one run, one pose end to end,
the one compiled call of the fused path (``kernels.wahba_fused.local_certify_wahba``) within it,
the same call stopped before the frame candidates (the local solve's share; outside the pose's
time), and the arithmetic it cannot avoid, each primitive in a compiled loop: the cost matrix of the
landmarks, one 13x13 symmetric eigen-decomposition (the certificate and the radius share it),
one 3x3 SVD (the closed-form start), one 10x10 Cholesky solve (a Newton step).

``--stages`` (``--case wahba|range``, ``local_certify``) times each stage of the route
(:data:`STAGES`: the validation, the compiled call, the judge, the verdict, the assembly) per pose.
``--ab COMMIT`` times ``local_certify`` of this tree against COMMIT's (``git archive``, imported as
``autotight_ros_ref``), alternated pose by pose in one process.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
from collections import Counter, defaultdict

import numpy as np

from . import ours
from .config import RANGE_HEADLINE_ANCHORS, WAHBA_LANDMARKS
from .instances import range_instances, stereo_instances


def profile(
    case: str, strategy: str, calls: int, top: int, n_landmarks: int = WAHBA_LANDMARKS
) -> str:
    if case == "wahba":
        solve = ours.make_ours_wahba(strategy)
        insts = stereo_instances(1, 20, n_landmarks)
    else:
        solve = ours.make_ours_range(strategy)
        insts = range_instances(1, 20, RANGE_HEADLINE_ANCHORS)
    for inst in insts[:5]:
        solve(inst)
    methods: Counter = Counter()
    stages: dict = defaultdict(list)
    prof = cProfile.Profile()
    prof.enable()
    for k in range(calls):
        est = solve(insts[k % len(insts)])
        methods[est.method] += 1
        for stage, ms in est.timings.items():
            stages[stage].append(ms)
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("cumulative").print_stats(top)
    lines = [
        f"{case} / {strategy}: {calls} solves",
        "paths: " + ", ".join(f"{m} {100 * c / calls:.0f} %" for m, c in methods.most_common()),
        "mean stage times [ms] over the calls that ran the stage (Estimate.timings): "
        + ", ".join(f"{s} {np.mean(v):.3f}" for s, v in stages.items()),
    ]
    return "\n".join(lines) + "\n" + buf.getvalue()


def _floor_kernels():
    """Compiled loops over the primitives of one certified pose (not cached: benchmark only)."""
    import numba

    from autotight_ros.kernels.small import cholesky_lower, cholesky_solve
    from autotight_ros.kernels.wahba_terms import wahba_cost_matrix

    @numba.njit
    def eigh_loop(n, H):
        s = 0.0
        for _ in range(n):
            s += np.linalg.eigh(H)[0][0]
        return s

    @numba.njit
    def svd_loop(n, A):
        s = 0.0
        for _ in range(n):
            s += np.linalg.svd(A)[1][0]
        return s

    @numba.njit
    def newton_loop(n, A, b):
        s = 0.0
        for _ in range(n):
            L, _ok = cholesky_lower(A)
            s += cholesky_solve(L, b)[0]
        return s

    @numba.njit
    def cost_loop(n, m, p, W):
        s = 0.0
        for _ in range(n):
            s += wahba_cost_matrix(m, p, W)[0, 0]
        return s

    return eigh_loop, svd_loop, newton_loop, cost_loop


def floor_profile(calls: int, n_landmarks: int = WAHBA_LANDMARKS) -> str:
    """Median per pose [us]: the estimate, its fused kernel call, and the primitives (``--floor``)."""
    import time

    from autotight_ros.kernels import wahba_fused as _kf

    solve = ours.make_ours_wahba("local_certify")
    insts = stereo_instances(1, 20, n_landmarks)
    kernel_us: list[float] = []
    solve_us: list[float] = []
    inner = _kf.local_certify_wahba

    last_args: list = []

    def timed(*args):
        last_args[:] = args
        t0 = time.perf_counter()
        try:
            return inner(*args)
        finally:
            kernel_us.append((time.perf_counter() - t0) * 1e6)

    rng = np.random.default_rng(0)
    A = rng.standard_normal((13, 13))
    H = A @ A.T
    B = rng.standard_normal((10, 10))
    spd, b = B @ B.T + 10 * np.eye(10), rng.standard_normal(10)
    m = rng.standard_normal((n_landmarks, 3))
    W = np.tile(np.eye(3), (n_landmarks, 1, 1))
    eigh_loop, svd_loop, newton_loop, cost_loop = _floor_kernels()
    prims = {
        "eigh 13x13": lambda k: eigh_loop(k, H),
        "svd 3x3": lambda k: svd_loop(k, A[:3, :3].copy()),
        "cholesky solve 10x10": lambda k: newton_loop(k, spd, b),
        f"cost matrix Q ({n_landmarks} landmarks)": lambda k: cost_loop(k, m, m + 0.1, W),
    }
    for fn in prims.values():
        fn(2)
    for inst in insts[:5]:
        solve(inst)
    per: dict[str, list[float]] = {name: [] for name in prims}
    total_us: list[float] = []
    _kf.local_certify_wahba = timed
    try:
        for k in range(calls):
            t0 = time.perf_counter()
            solve(insts[k % len(insts)])
            total_us.append((time.perf_counter() - t0) * 1e6)
            # the same call without the frame candidates (``P_FRAME_STEPS`` -1: it returns
            # after the local solve, shift, sigma, preamble and bound), outside the pose's time
            params = last_args[4].copy()
            params[_kf.P_FRAME_STEPS] = -1
            t0 = time.perf_counter()
            inner(*last_args[:4], params, *last_args[5:])
            solve_us.append((time.perf_counter() - t0) * 1e6)
            if k % 10 == 0:  # the primitives interleaved with the poses (same load)
                for name, fn in prims.items():
                    t0 = time.perf_counter()
                    fn(200)
                    per[name].append((time.perf_counter() - t0) * 1e6 / 200)
    finally:
        _kf.local_certify_wahba = inner
    total, kern = float(np.median(total_us)), float(np.median(kernel_us))
    local = float(np.median(solve_us))
    lines = [
        f"wahba / local_certify, {n_landmarks} landmarks, {calls} poses: median us per pose"
        f" ({_compiled_with()})",
        f"  estimate (WahbaEstimator.estimate)          {total:8.1f}",
        f"  compiled call local_certify_wahba           {kern:8.1f}",
        f"    of which up to the bound (no candidates)  {local:8.1f}",
        f"    the frame candidates, radius, information {kern - local:8.1f}",
        f"  Python around it (verdict, Estimate)        {total - kern:8.1f}",
        "arithmetic primitives, median us per call (compiled loop):",
    ]
    lines += [f"  {name:<42s}{float(np.median(v)):8.2f}" for name, v in per.items()]
    return "\n".join(lines)


#: (module, qualified name) of the stages of one ``local_certify`` pose, outermost first
STAGES = {
    "wahba": (
        ("autotight_ros.estimators.wahba", "WahbaEstimator._estimate"),
        ("autotight_ros.estimators.wahba", "_Checked.__init__"),
        ("autotight_ros.estimators.core", "SolverCore.run_local_certify"),
        ("autotight_ros.estimators.wahba", "_WahbaAdapter.local_step"),
        ("autotight_ros.kernels.wahba_fused", "local_certify_wahba"),
        ("autotight_ros.estimators.wahba", "_WahbaAdapter._step_certificate"),
        ("autotight_ros.sdp.judge", "judgement"),
        ("autotight_ros.sdp.judge", "Judge.publish"),
        ("autotight_ros.sdp.certificate", "Certifier.certify"),
        ("autotight_ros.sdp.judge", "Judge.evaluate"),
        ("autotight_ros.sdp.judge", "Judge.certificate"),
        ("autotight_ros.estimators.wahba", "_WahbaAdapter.cost_roundoff"),
        ("autotight_ros.estimators.core", "local_certify_verdict"),
        ("autotight_ros.estimators.wahba", "finish_estimate"),
    ),
    "range": (
        ("autotight_ros.estimators.range_only", "RangeOnlyEstimator._estimate"),
        ("autotight_ros.estimators.core", "SolverCore.run_local_certify"),
        ("autotight_ros.estimators.range_only", "_RangeAdapter.local_step"),
        ("autotight_ros.estimators.range_only", "certified_fix"),
        ("autotight_ros.sdp.certificate", "Certifier.certify"),
        ("autotight_ros.sdp.judge", "Judge.evaluate"),
        ("autotight_ros.sdp.judge", "Judge.certificate"),
        ("autotight_ros.estimators.range_only", "_RangeAdapter.cost_roundoff"),
        ("autotight_ros.estimators.core", "local_certify_verdict"),
        ("autotight_ros.estimators.range_only", "published_cost"),
    ),
}


def stage_profile(case: str, calls: int, n_landmarks: int = WAHBA_LANDMARKS) -> str:
    """Median us per pose of each stage of ``STAGES`` (inclusive; each wrapped in a timer,
    ~0.2 us added per stage), ``--stages``: where the Python around the compiled call goes."""
    import importlib
    import time

    times: dict[str, list[int]] = {}
    saved = []

    def timed(name, fn):
        rec = times.setdefault(name, [])

        def wrapper(*args, **kwargs):
            t0 = time.perf_counter_ns()
            try:
                return fn(*args, **kwargs)
            finally:
                rec.append(time.perf_counter_ns() - t0)

        return wrapper

    for mod_name, qual in STAGES[case]:
        owner = importlib.import_module(mod_name)
        *path, attr = qual.split(".")
        for part in path:
            owner = getattr(owner, part)
        saved.append((owner, attr, owner.__dict__[attr] if path else getattr(owner, attr)))
        setattr(owner, attr, timed(qual, getattr(owner, attr)))
    try:
        if case == "wahba":
            solve = ours.make_ours_wahba("local_certify")
            insts = stereo_instances(1, 20, n_landmarks)
        else:
            solve = ours.make_ours_range("local_certify")
            insts = range_instances(1, 20, RANGE_HEADLINE_ANCHORS)
        for inst in insts[:5]:
            solve(inst)
        for rec in times.values():
            rec.clear()
        total = []
        for k in range(calls):
            t0 = time.perf_counter_ns()
            solve(insts[k % len(insts)])
            total.append(time.perf_counter_ns() - t0)
    finally:
        for owner, attr, fn in saved:
            setattr(owner, attr, fn)
    lines = [
        f"{case} / local_certify, {calls} poses: median us per pose (calls per pose)",
        f"  {'estimate, whole pose':<44s}{np.median(total) / 1e3:8.1f}",
    ]
    for name, rec in times.items():
        if rec:
            lines.append(f"  {name:<44s}{np.median(rec) / 1e3:8.1f}  ({len(rec) / calls:.2f})")
    return "\n".join(lines)


def _compiled_with() -> str:
    """The LLVM optimisation level numba compiles with in this process (``NUMBA_OPT``) and the
    kernel cache: a cached kernel keeps the level it was compiled at, so A/B runs name both."""
    import os

    import numba

    cache = os.environ.get("AUTOTIGHT_KERNEL_CACHE", "the venv's kernel cache")
    return f"NUMBA_OPT {getattr(numba.config.OPT, '_raw_value', numba.config.OPT)}, cache {cache}"


def _reference_package(commit: str, where: str) -> str:
    """``autotight_ros`` of ``commit`` (``git archive``) as the package ``autotight_ros_ref``
    under ``where``, with its own kernel cache (``AUTOTIGHT_REF_KERNEL_CACHE``, default
    ``where/kernels``) so that both trees' kernels stay cached side by side."""
    import os
    import re
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    out = Path(where)
    pkg = out / "autotight_ros_ref"
    if not pkg.is_dir():
        out.mkdir(parents=True, exist_ok=True)
        tar = subprocess.run(
            ["git", "archive", commit, "autotight_ros", "config"],
            cwd=root,
            check=True,
            capture_output=True,
        ).stdout
        subprocess.run(["tar", "-x", "-C", str(out)], input=tar, check=True)
        (out / "autotight_ros").rename(pkg)
        for f in pkg.rglob("*.py"):
            text = re.sub(r"\bautotight_ros\b", "autotight_ros_ref", f.read_text())
            if f.name == "backend.py" and f.parent.name == "kernels":
                text = text.replace("AUTOTIGHT_KERNEL_CACHE", "AUTOTIGHT_REF_KERNEL_CACHE")
                text = text.replace("_KernelCacheLocator", "_RefKernelCacheLocator")
            f.write_text(text)
    os.environ.setdefault("AUTOTIGHT_REF_KERNEL_CACHE", str(out / "kernels"))
    return str(out)


def ab_profile(commit: str, calls: int, where: str) -> str:
    """p50 per pose of ``local_certify`` (Wahba, range-only) of this tree against ``commit``,
    alternated pose by pose in one process on the benchmark instances (``--ab``); the first run
    compiles the reference's kernels (minutes)."""
    import importlib
    import sys
    import time

    sys.path.insert(0, _reference_package(commit, where))
    ref = importlib.import_module("autotight_ros_ref.estimators")
    from autotight_ros.estimators import EstimatorConfig, RangeOnlyEstimator, WahbaEstimator

    lines = [
        f"local_certify, this tree against {commit}, {calls} poses each, interleaved "
        f"({_compiled_with()}):"
    ]
    for case in ("wahba", "range"):
        if case == "wahba":
            cur = WahbaEstimator(EstimatorConfig(strategy="local_certify"))
            old = ref.WahbaEstimator(ref.EstimatorConfig(strategy="local_certify"))
            insts = stereo_instances(1, 20, WAHBA_LANDMARKS)
        else:
            cur = RangeOnlyEstimator(EstimatorConfig(strategy="local_certify"))
            old = ref.RangeOnlyEstimator(ref.EstimatorConfig(strategy="local_certify"))
            insts = range_instances(1, 20, RANGE_HEADLINE_ANCHORS)
        for inst in insts:  # warm-up, and the same decision on every instance
            a, b = cur.estimate(inst.meas), old.estimate(inst.meas)
            if (str(a.status), a.certified, str(a.method)) != (
                str(b.status),
                b.certified,
                str(b.method),
            ):
                raise RuntimeError(f"{case}: decisions differ: {a} / {b}")
        times: dict[str, list[float]] = {"ref": [], "cur": []}
        for k in range(calls):
            meas = insts[k % len(insts)].meas
            pair = (("ref", old), ("cur", cur)) if k % 2 else (("cur", cur), ("ref", old))
            for name, est in pair:
                t0 = time.perf_counter()
                est.estimate(meas)
                times[name].append((time.perf_counter() - t0) * 1e3)
        r, c = float(np.median(times["ref"])), float(np.median(times["cur"]))
        lines.append(f"  {case}: p50 {r:.4f} ms at {commit}, {c:.4f} ms now ({c / r:.2f}x)")
    return "\n".join(lines)


def sdp_route_ab(calls: int, n_landmarks: int = WAHBA_LANDMARKS) -> str:
    """Wahba ``sdp`` per pose with the one compiled SDP call of ``sdp.fast`` against the Python
    route (``IpmSdp`` + numpy assembly), interleaved pose by pose (``--sdp-ab``)."""
    import time

    from autotight_ros.estimators import EstimatorConfig, WahbaEstimator
    from autotight_ros.sdp import fast

    made: list = []
    init = fast.FastSdpSolver.__init__

    def record(self, *args, **kwargs):
        init(self, *args, **kwargs)
        made.append((self, self._fused))

    fast.FastSdpSolver.__init__ = record
    try:
        est = WahbaEstimator(EstimatorConfig(strategy="sdp"))
        insts = stereo_instances(1, 20, n_landmarks)
        for inst in insts[:5]:
            est.estimate(inst.meas)
    finally:
        fast.FastSdpSolver.__init__ = init
    times: dict[str, list[float]] = {"fused": [], "python": []}
    for k in range(calls):
        for route in ("fused", "python") if k % 2 == 0 else ("python", "fused"):
            for solver, fused in made:
                solver._fused = fused if route == "fused" else None
            t0 = time.perf_counter()
            est.estimate(insts[k % len(insts)].meas)
            times[route].append((time.perf_counter() - t0) * 1e3)
    for solver, fused in made:
        solver._fused = fused
    f, p = float(np.median(times["fused"])), float(np.median(times["python"]))
    return (
        f"wahba / sdp, {n_landmarks} landmarks, {calls} poses per route, interleaved: "
        f"p50 {f:.3f} ms with the compiled SDP call, {p:.3f} ms with the Python route "
        f"(ratio {f / p:.2f})"
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.profile_ours", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--case", choices=("wahba", "range"), default="wahba")
    parser.add_argument(
        "--strategy", choices=tuple(ours.STRATEGIES.values()), default="local_certify"
    )
    parser.add_argument("--calls", type=int, default=300)
    parser.add_argument("--top", type=int, default=25)
    parser.add_argument("--landmarks", type=int, default=WAHBA_LANDMARKS)
    parser.add_argument(
        "--floor", action="store_true", help="local_certify against its arithmetic (Wahba)"
    )
    parser.add_argument(
        "--sdp-ab", action="store_true", help="Wahba sdp: compiled SDP call vs Python route"
    )
    parser.add_argument(
        "--stages", action="store_true", help="local_certify: median time of each stage"
    )
    parser.add_argument(
        "--ab", metavar="COMMIT", help="local_certify: this tree against COMMIT, interleaved"
    )
    parser.add_argument(
        "--ab-dir", default="/tmp/autotight_ab", help="where --ab keeps COMMIT's package"
    )
    args = parser.parse_args(argv)
    if args.ab:
        print(ab_profile(args.ab, args.calls, args.ab_dir))
        return 0
    if args.stages:
        print(stage_profile(args.case, args.calls, args.landmarks))
        return 0
    if args.sdp_ab:
        print(sdp_route_ab(args.calls, args.landmarks))
        return 0
    if args.floor:
        print(floor_profile(args.calls, args.landmarks))
        return 0
    print(profile(args.case, args.strategy, args.calls, args.top, args.landmarks))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
