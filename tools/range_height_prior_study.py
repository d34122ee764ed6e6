"""Declared tag height as a measurement of the range-only problem: is the relaxation still tight,
and which mirror twin does the prior pick? A study, not a node route.

The height prior ``w_h (x_z - h0)^2`` is one more squared residual linear in the lifted vector
``[1, x, |x|^2]`` of paper 000 eq 27 (row ``[-h0, 0, 0, 1, 0]``), so ``Q + w_h p p^T`` is the cost
matrix of the same QCQP with the same constraint (``h z = |x|^2``, ``RangeOnlyLifter``) and the
constraint templates are untouched (they depend on the lifting, not on the cost). Per window:
SDP relaxation (cvxpy + Clarabel) of eq 26 weighted as the package does
(``estimators.range_only.range_weights``), with and without the prior; rank-tight when the
eigenvalue ratio of the optimal moment matrix (SVR) >= 1e6 and cost-tight when the rounded fix's
cost is within 1e-6 relative of the SDP bound; both mirror twins polished (scipy least_squares)
to say which the prior picks; error against the mocap tag position. Calibration (per-anchor bias
and sigma) and ``h0`` (the median mocap tag height) come from the *first half* of each run; rows
are per half.

    python tools/range_height_prior_study.py --runs loop-2d_s5 loop-3d_s5 --sigma-h 0.1 \
        --out tools/results/range_height_prior_study.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

CHI2_3_99 = 11.344866730144373


def lifted_rows(A: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Rows [r^2 - |a|^2, 2 a, -1] of eq 26 (z lifting): row . [1, x, |x|^2] = r^2 - |x - a|^2."""
    R = np.empty((len(A), 5))
    R[:, 0] = r * r - np.sum(A * A, axis=1)
    R[:, 1:4] = 2.0 * A
    R[:, 4] = -1.0
    return R


def cost_matrix(A, r, s, h0: float | None, sigma_h: float) -> np.ndarray:
    """Weighted eq 26 (weights 1 / (4 s^2 (r^2 + s^2))) plus the height row when h0 is given."""
    R = lifted_rows(A, r)
    w = 1.0 / (4.0 * s * s * (r * r + s * s))
    Q = R.T @ (w[:, None] * R)
    if h0 is not None:
        p = np.array([-h0, 0.0, 0.0, 1.0, 0.0])
        Q += np.outer(p, p) / sigma_h**2
    return Q


def lift(x: np.ndarray) -> np.ndarray:
    return np.concatenate([[1.0], x, [x @ x]])


def solve_sdp(Q: np.ndarray):
    """min <Q, X> s.t. X00 = 1, X04 = X11 + X22 + X33 (h z = |x|^2), X >= 0 (Clarabel)."""
    import cvxpy as cp

    scale = float(np.linalg.norm(Q))
    X = cp.Variable((5, 5), PSD=True)
    cons = [X[0, 0] == 1, X[0, 4] == X[1, 1] + X[2, 2] + X[3, 3]]
    prob = cp.Problem(cp.Minimize(cp.trace((Q / scale) @ X)), cons)
    prob.solve(solver=cp.CLARABEL)
    if X.value is None:
        return None, math.nan, math.nan
    ev = np.linalg.eigvalsh(X.value)
    svr = ev[-1] / max(abs(ev[-2]), 1e-300)
    return X.value, svr, float(prob.value) * scale


def polish(A, r, s, h0, sigma_h, x0):
    """Local minimiser of weighted eq 26 (+ prior) from x0 (scipy least_squares on the lifted
    residuals)."""
    from scipy.optimize import least_squares

    w = np.sqrt(1.0 / (4.0 * s * s * (r * r + s * s)))

    def res(x):
        e = w * (r * r - np.sum((A - x) ** 2, axis=1))
        return e if h0 is None else np.append(e, (x[2] - h0) / sigma_h)

    return least_squares(res, x0, method="lm").x


def mirror(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """x mirrored through the anchors' best-fit plane."""
    c = A.mean(axis=0)
    n = np.linalg.svd(A - c)[2][-1]
    return x - 2.0 * ((x - c) @ n) * n


def main(argv=None) -> int:
    from autotight_ros.bags import range_robust_eval as E
    from autotight_ros.bags.convert_starloc import convert_starloc
    from autotight_ros.calibration.range_noise import calibrate_ranges
    from autotight_ros.estimators.consistency import chi2_bound

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--datasets", type=Path, default=Path("../shared/datasets"))
    p.add_argument("--runs", nargs="*", default=["loop-2d_s5", "loop-3d_s5"])
    p.add_argument("--sigma-h", type=float, default=0.1, help="declared height sigma [m]")
    p.add_argument("--max-error-m", type=float, default=1.0)
    p.add_argument("--max-windows", type=int, default=None)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    root = args.datasets / "starloc"
    out = {"command": " ".join(["tools/range_height_prior_study.py"] + (argv or sys.argv[1:]))}
    rows = []
    for run in args.runs:
        rec = convert_starloc(root, run, kinds=["uwb"])
        heard = sorted({q.anchor_id for q in rec.ranges} & set(rec.anchors.ids.tolist()))
        t0, t1 = rec.ranges[0].stamp_ns, rec.ranges[-1].stamp_ns
        ts = t0 + 0.5 * (t1 - t0)
        first = [q for q in rec.ranges if q.stamp_ns <= ts]
        cal = calibrate_ranges(
            rec.anchors, [q.anchor_id for q in first], [q.range for q in first]
        ).calibration()
        wins = [
            w
            for w in E.node_windows(rec, np.array(heard))
            if rec.gt_tag_position_at(w[0]) is not None
        ]
        wins = wins[: args.max_windows]
        gz = [rec.gt_tag_position_at(w[0])[2] for w in wins if w[0] <= ts]
        h0 = float(np.median(gz))  # declared height: median mocap tag z of the first half
        per = {}
        for st, ids, r, var in wins:
            gt = rec.gt_tag_position_at(st)
            rr, ss = cal.apply(ids, r, E._sigmas(var, 0.1))
            A, known = rec.anchors.lookup(ids)
            A, rr, ss = A[known], rr[known], ss[known]
            if len(rr) < 4:
                continue
            half = "2nd" if st > ts else "1st"
            for mode, h in (("no prior", None), ("height prior", h0)):
                Q = cost_matrix(A, rr, ss, h, args.sigma_h)
                X, svr, lower = solve_sdp(Q)
                if X is None:
                    continue
                x = polish(A, rr, ss, h, args.sigma_h, X[1:4, 0] / X[0, 0])
                tw = polish(A, rr, ss, h, args.sigma_h, mirror(A, x))
                c_x, c_t = float(lift(x) @ Q @ lift(x)), float(lift(tw) @ Q @ lift(tw))
                if c_t < c_x:
                    x, tw, c_x, c_t = tw, x, c_t, c_x
                cost_tight = c_x - lower <= 1e-6 * max(abs(c_x), 1.0) + 1e-9
                rank_tight = svr >= 1e6
                distinct = np.linalg.norm(tw - x) > 0.05
                dchi2 = c_t - c_x if distinct else math.inf
                # chi-square of ranges (+ prior) and the Gauss-Newton covariance of the fix
                d = np.linalg.norm(A - x, axis=1)
                J = (x - A) / d[:, None]
                info = (J / (ss * ss)[:, None]).T @ J
                if h is not None:
                    info[2, 2] += 1.0 / args.sigma_h**2
                try:
                    semi = math.sqrt(CHI2_3_99 * np.max(np.linalg.eigvalsh(np.linalg.inv(info))))
                except np.linalg.LinAlgError:
                    semi = math.inf
                chi2 = float(np.sum(((rr - d) / ss) ** 2)) + (
                    ((x[2] - h) / args.sigma_h) ** 2 if h is not None else 0.0
                )
                dof = len(rr) + (1 if h is not None else 0) - 3
                trusted = bool(
                    rank_tight
                    and cost_tight
                    and dchi2 > 9.0
                    and chi2 <= chi2_bound(dof, 0.999)
                    and semi <= args.max_error_m
                )
                err = float(np.linalg.norm(x - gt))
                twin_err = float(np.linalg.norm(tw - gt)) if distinct else math.inf
                per.setdefault((half, mode), []).append(
                    (trusted, err, rank_tight, cost_tight, dchi2, twin_err < err, semi)
                )
        for (half, mode), v in sorted(per.items()):
            tr = [q for q in v if q[0]]
            e = np.array([q[1] for q in tr])
            rows.append(
                {
                    "run": run,
                    "half": half,
                    "mode": mode,
                    "h0_m": h0,
                    "sigma_h_m": args.sigma_h,
                    "windows": len(v),
                    "rank_tight_pct": 100.0 * np.mean([q[2] for q in v]),
                    "cost_tight_pct": 100.0 * np.mean([q[3] for q in v]),
                    "mirror_separated_pct": 100.0 * np.mean([q[4] > 9.0 for q in v]),
                    "distinct_twin_nearer_truth_pct": 100.0 * np.mean([q[5] for q in v]),
                    "trusted_pct": 100.0 * len(tr) / len(v),
                    "rmse_trusted_m": float(np.sqrt(np.mean(e**2))) if len(e) else math.nan,
                    "max_trusted_m": float(e.max()) if len(e) else math.nan,
                    "rmse_all_m": float(np.sqrt(np.mean(np.array([q[1] for q in v]) ** 2))),
                }
            )
            print(json.dumps(rows[-1]), flush=True)
    out["rows"] = rows
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1, default=float))
    return 0


if __name__ == "__main__":
    t = time.time()
    rc = main()
    print(f"{time.time() - t:.0f} s", file=sys.stderr)
    sys.exit(rc)
