#!/usr/bin/env python3
"""What a warm start saves the SDP interior-point method (paper 000 eq 7/8), measured.

For each Wahba pose, the cost Q and the lifted local solution x of the default route
(``local_certify``, hooked at the certificate call, both in that route's conditioned units) are
recorded; the dual SDP on Q is then solved by the compiled IPM (``kernels.sdp_ipm.ipm_solve_from``
on the block of the constrained coordinates, free ones eliminated as ``sdp.ipm`` does) from

* ``cold``: the shipped start ``X = START_X I``, ``S = START_S I``, ``y = 0``;
* ``warm w``: ``X = (1 - w) x_s x_s^T + w I`` (x scaled to ``<M_0, X> = 1``), S and y cold;
* ``oracle w``: ``X`` as above from the cold solution's top eigenvector and
  ``(S, y) = (1 - w) (S*, y*) + w (START_S I, 0)`` from the cold solution itself: a bound on
  what any start built from a local solution and its multipliers can save.

Two pose sets: ``bench`` (the ``make bench`` instances, 20 landmarks: the local solution is the
certified optimum, the best warm start a local solution gives) and ``fallback`` (random initial
poses, 6 landmarks, low noise, kept when the default route fell back to the SDP: the poses where
the route runs by default). Per start: mean iterations, p50 solve time (kernel only, starts
interleaved pose by pose) and the largest change of the returned multipliers
``max |y - y_cold| / max |y_cold|`` (the certificate and its radius are built from y).

``--route``: the same question for the whole ``strategy="sdp"`` route on the poses of
tools/sdp_decisions.py, with the shipped start against cold starts ``S = eta I`` of other
scales (the start a per-problem tuning would change): IPM iterations per problem size, the
certified count, and the ratio of the certificate radius to the shipped start's, pose by pose.

Usage: ``tools/sdp_warm_start.py [--poses 200] [--route 1200] [--out FILE]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from autotight_ros.estimators import EstimatorConfig, WahbaEstimator
from autotight_ros.kernels.sdp_ipm import START_S, START_X, ipm_solve_from
from autotight_ros.problems.wahba import simulate_stereo
from autotight_ros.types import Method, Pose, Strategy
from benchmarks.instances import stereo_instances

WEIGHTS = (0.5, 0.2)


def _recorder(est: WahbaEstimator) -> list:
    """Hook the certificate call of ``est``'s local route: appends (Q, x) per pose."""
    est.estimate(stereo_instances(0, 1, 20)[0].meas)  # builds the core
    core = est._core
    assert core is not None
    seen: list = []
    certify = core.certifier.certify

    def spy(Q: Any, x_hat: Any, *args: Any, **kwargs: Any) -> Any:
        if kwargs.get("multipliers") is None:
            seen.append((np.array(Q, dtype=float), np.array(x_hat, dtype=float)))
        return certify(Q, x_hat, *args, **kwargs)

    core.certifier.certify = spy  # type: ignore[method-assign]
    return seen


def bench_poses(count: int) -> list:
    est = WahbaEstimator(EstimatorConfig())
    seen = _recorder(est)
    for inst in stereo_instances(1, count, 20):
        est.estimate(inst.meas)
    return seen[:count]


def fallback_poses(count: int, tries: int = 40) -> list:
    """(Q, x_local) of poses where the default route's local solution was not certified."""
    est = WahbaEstimator(EstimatorConfig())
    seen = _recorder(est)
    out: list = []
    rng = np.random.default_rng(7)
    for _ in range(count * tries):
        if len(out) >= count:
            break
        _, meas = simulate_stereo(rng, noise=0.5, n_landmarks=6)
        q = rng.standard_normal(4)
        w, x, y, z = q / np.linalg.norm(q)
        C = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        before = len(seen)
        res = est.estimate(meas, init=Pose(C=C, t=rng.standard_normal(3)))
        if res.method == Method.SDP_FALLBACK and len(seen) > before:
            out.append(seen[-1])
    return out


class Reduced:
    """The IPM data of the estimator's SDP (constrained block ``s``) and the reduced cost."""

    def __init__(self) -> None:
        est = WahbaEstimator(EstimatorConfig())
        est.estimate(stereo_instances(0, 1, 20)[0].meas)
        assert est._core is not None
        solver = est._core.sdp
        ipm = solver._ipm
        assert ipm is not None and ipm.block is not None
        self.d, self.s, self.f, self.b = ipm.block, ipm.s, ipm.f, ipm.b
        st = solver.settings
        self.tols = (st.tol_gap_abs, st.tol_gap_rel, st.tol_feas, st.max_iter)

    def cost(self, Q: np.ndarray) -> np.ndarray:
        """Q' = Q_ss - Q_sf Q_ff^-1 Q_fs of the conditioned Q (sdp.ipm docstring)."""
        Qs = 0.5 * (Q + Q.T)
        Qn = Qs / np.linalg.norm(Qs)
        s, f = self.s, self.f
        Qr = Qn[np.ix_(s, s)] - Qn[np.ix_(s, f)] @ np.linalg.solve(
            Qn[np.ix_(f, f)], Qn[np.ix_(f, s)]
        )
        return np.ascontiguousarray(0.5 * (Qr + Qr.T))

    def solve(self, Qr: Any, X0: Any, y0: Any, S0: Any) -> tuple:
        d = self.d
        t0 = time.perf_counter()
        X, y, S, code, it = ipm_solve_from(
            Qr, d.ptr, d.ri, d.ci, d.vv, self.b, d.Lg, X0, y0, S0, *self.tols
        )
        return X, y, S, int(code), int(it), (time.perf_counter() - t0) * 1e3

    def primal_start(self, x_s: np.ndarray, w: float) -> np.ndarray:
        M0 = self.d.mats[0]
        x_s = x_s / np.sqrt(max(float(x_s @ M0 @ x_s), 1e-300))
        return (1.0 - w) * np.outer(x_s, x_s) + w * START_X * np.eye(len(x_s))


def study(red: Reduced, poses: list) -> dict:
    ns, m = len(red.s), len(red.b)
    cold = (START_X * np.eye(ns), np.zeros(m), START_S * np.eye(ns))
    rows: dict[str, dict[str, list]] = {}

    def add(name: str, it: int, ms: float, code: int, dy: float) -> None:
        r = rows.setdefault(name, {"it": [], "ms": [], "failed": [], "dy": []})
        r["it"].append(it)
        r["ms"].append(ms)
        r["failed"].append(code != 0)
        r["dy"].append(dy)

    for k, (Q, x) in enumerate(poses):
        Qr = red.cost(Q)
        X1, y1, S1, c1, it1, ms1 = red.solve(Qr, *cold)
        scale = max(float(np.max(np.abs(y1))), 1e-300)
        ev, V = np.linalg.eigh(X1)
        starts = {"cold": cold}
        for w in WEIGHTS:
            starts[f"warm {w}"] = (red.primal_start(x[red.s], w), cold[1], cold[2])
            starts[f"oracle {w}"] = (
                red.primal_start(V[:, -1], w),
                (1.0 - w) * y1,
                (1.0 - w) * S1 + w * START_S * np.eye(ns),
            )
        names = list(starts)
        if k % 2:
            names.reverse()
        for name in names:  # interleaved: every start on the same pose, order alternating
            X, y, S, code, it, ms = red.solve(Qr, *starts[name])
            add(name, it, ms, code, float(np.max(np.abs(y - y1))) / scale)
    return {
        name: {
            "mean_iterations": float(np.mean(r["it"])),
            "p50_ms": float(np.median(r["ms"])),
            "failed": int(np.sum(r["failed"])),
            "max_rel_dy": float(np.max(r["dy"])),
            "poses_dy_above_1e-6": int(np.sum(np.asarray(r["dy"]) > 1e-6)),
        }
        for name, r in rows.items()
    }


def route_study(n: int, etas: tuple[float, ...] = (0.1, 0.25)) -> dict:
    """Radius and iterations of the ``strategy="sdp"`` route with the IPM started at
    ``S = eta I`` against the shipped ``START_S`` (``FastSdpSolver``'s compiled-call arguments
    patched per estimator; every start on the same pose, order alternating)."""
    from autotight_ros.estimators import RangeOnlyEstimator
    from autotight_ros.kernels import sdp_post
    from autotight_ros.sdp import fast
    from tools.sdp_decisions import _poses

    made = fast.FastSdpSolver._fused_arguments
    starts = (START_S, *etas)
    ests: dict[float, dict[str, Any]] = {}
    for eta in starts:

        def patched(self: Any, eta: float = eta) -> tuple:
            args = list(made(self))
            args[18] = eta  # START_S of solve_and_assemble
            return tuple(args)

        fast.FastSdpSolver._fused_arguments = patched  # type: ignore[method-assign]
        cfg = EstimatorConfig(strategy=Strategy.SDP)
        ests[eta] = {"wahba": WahbaEstimator(cfg), "range": RangeOnlyEstimator(cfg)}
    fast.FastSdpSolver._fused_arguments = made  # type: ignore[method-assign]
    kernel = sdp_post.solve_and_assemble
    iterations: dict[str, list[int]] = {}

    def spy(Q: Any, *args: Any) -> Any:
        out = kernel(Q, *args)
        iterations.setdefault(f"eta {args[18]:g}, n {Q.shape[0]}", []).append(int(out[1]))
        return out

    sdp_post.solve_and_assemble = spy
    radius: dict[float, dict[str, list[float]]] = {e: {"wahba": [], "range": []} for e in starts}
    certified = dict.fromkeys(starts, 0)
    try:
        for k, (kind, meas) in enumerate(_poses(n)):
            for eta in starts if k % 2 else starts[::-1]:
                est = ests[eta][kind].estimate(meas)
                r = est.radius_pos_m
                radius[eta][kind].append(float(r) if r is not None else float("nan"))
                certified[eta] += bool(est.certified)
    finally:
        sdp_post.solve_and_assemble = kernel
    out: dict[str, Any] = {
        "mean_iterations": {k: float(np.mean(v)) for k, v in sorted(iterations.items())},
        "certified": {f"eta {e:g}": c for e, c in certified.items()},
    }
    for eta in etas:
        for kind in ("wahba", "range"):
            ratio = np.asarray(radius[eta][kind]) / np.asarray(radius[START_S][kind])
            ratio = ratio[np.isfinite(ratio)]
            out[f"radius_ratio eta {eta:g} {kind}"] = {
                "q05": float(np.quantile(ratio, 0.05)),
                "median": float(np.median(ratio)),
                "q95": float(np.quantile(ratio, 0.95)),
                "max": float(np.max(ratio)),
                "differ_1e-6": int(np.sum(np.abs(ratio - 1.0) > 1e-6)),
                "poses": int(len(ratio)),
            }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--poses", type=int, default=200)
    ap.add_argument("--route", type=int, default=0, help="poses of the route study (0: none)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    red = Reduced()
    sets = {"bench": bench_poses(args.poses), "fallback": fallback_poses(args.poses)}
    red.solve(
        red.cost(sets["bench"][0][0]),
        *(np.eye(len(red.s)), np.zeros(len(red.b)), np.eye(len(red.s))),
    )  # compiled before timing
    result: dict[str, Any] = {"load_average": os.getloadavg()[0]}
    for name, poses in sets.items():
        result[name] = {"poses": len(poses), **study(red, poses)}
        print(f"{name}: {len(poses)} poses (Wahba, IPM on the {len(red.s)}x{len(red.s)} block)")
        for start, r in result[name].items():
            if start == "poses":
                continue
            print(
                f"  {start:11s} iterations {r['mean_iterations']:5.2f}  p50 {r['p50_ms']:.3f} ms"
                f"  failed {r['failed']}  max |dy|/|y| {r['max_rel_dy']:.1e}"
                f"  poses |dy|/|y| > 1e-6: {r['poses_dy_above_1e-6']}"
            )
    if args.route:
        result["route"] = route_study(args.route)
        print(f"route, strategy sdp, {args.route} poses, cold start S = eta I:")
        for key, val in result["route"].items():
            print(f"  {key}: {json.dumps(val)}")
    print(f"load average {result['load_average']:.2f}")
    if args.out:
        args.out.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
