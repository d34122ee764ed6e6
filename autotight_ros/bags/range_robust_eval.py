"""Range-only accuracy and trust on identical windows: the package (robust on / off, per-anchor
calibration) against scipy ``least_squares`` (linear, soft_l1, cauchy) and a RANSAC-over-anchors
peer.

Windows are those of the range node (``nodes/range_window.py``: ``window_s`` 0.1 s, closed once
every anchor reported); protocols ``all`` (every anchor heard, the node default) and ``paper``
(4 anchors drawn once per run, seeded, paper 000 VII-B). The calibration (per-anchor bias and
sigma, ``calibration/range_noise.py``) is estimated on the *first half* of the run only
(``--calib-split``) and every number is reported on the second half too, which the calibration
never saw. Peers have no certificate: each fix they return counts as trusted for them. Errors are
against the dataset's mocap tag position at the window's stamp.

``python -m autotight_ros.bags.range_robust_eval --datasets ../shared/datasets --out DIR``
writes ``range_robust.csv``, ``range_robust.md`` and ``range_robust.json``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

RUNS = ("loop-2d-fast_s1", "loop-2d_s5", "loop-3d_s5")
ELLIPSE_99 = 11.344866730144373  # chi2.ppf(0.99, 3)
MAX_ERROR_M = 1.0  # the range node's max_error_m default
PEERS = ("scipy_linear", "scipy_soft_l1", "scipy_cauchy", "ransac_anchors")


def node_windows(rec, anchor_ids: np.ndarray, window_s: float = 0.1):
    """[(stamp_ns, ids, ranges, variances)] exactly as the range node groups them."""
    from autotight_ros.nodes.range_window import RangeWindow
    from msg_adapters.ranges import RangeReading

    chosen = {int(a) for a in anchor_ids}
    win = RangeWindow(window_s, anchors=chosen, close_on_all_anchors=True)
    out = []
    for s in rec.ranges:
        if s.anchor_id not in chosen:
            continue
        for b in win.add(
            RangeReading(
                anchor_id=int(s.anchor_id),
                range=float(s.range),
                stamp_ns=int(s.stamp_ns),
                variance=float(s.variance),
            )
        ):
            out.append((b.stamp_ns, b.anchor_ids, b.ranges, b.variances))
    b = win.flush()
    if b is not None:
        out.append((b.stamp_ns, b.anchor_ids, b.ranges, b.variances))
    return out


def _sigmas(variances, range_sigma: float) -> np.ndarray:
    v = np.asarray(variances, float)
    return np.sqrt(np.where(v > 0, v, range_sigma**2))


# ------------------------------------------------------------------------------------ methods
def _package(anchor_map, robust: bool, calibration, influence_gate: bool = False, height=None):
    """``height``: (tag_height_m, tag_height_sigma_m) declared, or None."""
    from autotight_ros.estimators import EstimatorConfig, RangeLocalizer
    from autotight_ros.estimators.range_robust import (
        RobustRangeConfig,
        RobustRangeLocalizer,
    )

    floor = 0.0 if calibration is None else float(calibration.position_sigma or 0.0)
    loc = RobustRangeLocalizer(
        RangeLocalizer(anchor_map, EstimatorConfig()),
        RobustRangeConfig(
            enabled=robust,
            position_sigma_m=floor,
            max_error_m=MAX_ERROR_M,
            uncalibrated=calibration is None,
            influence_gate=influence_gate,
            **(
                {}
                if height is None
                else {"tag_height_m": height[0], "tag_height_sigma_m": height[1]}
            ),
        ),
    )

    def solve(ids, r, s):
        if calibration is not None:
            r, s = calibration.apply(ids, r, s)
        t0 = time.perf_counter()
        e = loc.localize(ids, r, sigmas=s)
        ms = (time.perf_counter() - t0) * 1e3
        if not e.ok or e.position is None:
            return None, None, False, False, ms, e
        return np.asarray(e.position, float), e.covariance, bool(e.certified), e.trusted, ms, e

    return solve


def _scipy(anchor_map, loss: str, calibration):
    from scipy.optimize import least_squares

    from autotight_ros.local.range_gn import linear_trilateration
    from autotight_ros.types import RangeMeasurements

    def solve(ids, r, s):
        if calibration is not None:
            r, s = calibration.apply(ids, r, s)
        A, known = anchor_map.lookup(ids)
        A, r, s = A[known], r[known], s[known]
        t0 = time.perf_counter()
        if len(r) < 4:
            return None, None, False, False, 0.0, None
        x0 = linear_trilateration(RangeMeasurements(anchors=A, ranges=r, sigmas=s))
        sol = least_squares(
            lambda x: (r - np.linalg.norm(A - x, axis=1)) / s,
            x0,
            loss=loss,
            f_scale=1.0 if loss == "linear" else 2.0,
        )
        ms = (time.perf_counter() - t0) * 1e3
        return sol.x, None, False, True, ms, None

    return solve


def _ransac(anchor_map, calibration, iterations: int = 100, seed: int = 0):
    """RANSAC over anchors (peer): minimal 4-anchor fits, inliers within 3 sigma, refit."""
    from autotight_ros.estimators.range_robust import fit_subsets

    rng = np.random.default_rng(seed)

    def solve(ids, r, s):
        if calibration is not None:
            r, s = calibration.apply(ids, r, s)
        A, known = anchor_map.lookup(ids)
        A, r, s = A[known], r[known], s[known]
        n = len(r)
        if n < 4:
            return None, None, False, False, 0.0, None
        t0 = time.perf_counter()
        masks = np.zeros((iterations, n), bool)
        for k in range(iterations):
            masks[k, rng.choice(n, 4, replace=False)] = True
        _, _, res = fit_subsets(A, r, s, masks)
        count = (np.abs(res) <= 3.0).sum(axis=1)
        best = np.abs(res[int(np.argmax(count))]) <= 3.0
        if best.sum() < 4:
            best = np.ones(n, bool)
        x = fit_subsets(A, r, s, best[None])[0][0]
        return x, None, False, True, (time.perf_counter() - t0) * 1e3, None

    return solve


# ------------------------------------------------------------------------------------ scoring
def _rmse(v) -> float:
    v = np.asarray([x for x in v if np.isfinite(x)])
    return float(np.sqrt(np.mean(v**2))) if len(v) else math.nan


def summarise(out: list[tuple]) -> dict:
    """out: [(err_m or nan, certified, trusted, inside99 or None, ms, robust, n_outliers)]."""
    est = [o for o in out if np.isfinite(o[0])]
    tr = [o for o in est if o[2]]
    ins = [o[3] for o in tr if o[3] is not None]
    ms = [o[4] for o in out]
    return {
        "windows": len(out),
        "fixes": len(est),
        "percent_trusted": 100.0 * len(tr) / len(out) if out else math.nan,
        "rmse_trusted_m": _rmse([o[0] for o in tr]),
        "median_trusted_m": float(np.median([o[0] for o in tr])) if tr else math.nan,
        "max_trusted_m": max((o[0] for o in tr), default=math.nan),
        "trusted_over_1m": int(sum(o[0] > 1.0 for o in tr)),
        "ellipse99_coverage": float(np.mean(ins)) if ins else math.nan,
        "p50_ms": float(np.median(ms)) if ms else math.nan,
        "percent_consensus_outliers": (
            100.0 * sum(1 for o in tr if o[6] > 0) / len(tr) if tr else math.nan
        ),
    }


def with_position_floor(rec, readings, cal):
    """``cal`` with the position floor (calibration/range_position_floor.py) fitted on
    ``readings`` (those with a ground-truth tag position) of ``rec``."""
    import dataclasses

    from autotight_ros.calibration.range_position_floor import measure_position_floor

    gt = np.array(
        [r.gt_position if r.gt_position is not None else (math.nan,) * 3 for r in readings], float
    )
    try:
        floor = measure_position_floor(
            rec.anchors,
            [r.anchor_id for r in readings],
            [r.range for r in readings],
            _sigmas([r.variance for r in readings], 0.1),
            gt,
            cal,
        )
    except ValueError as err:  # too few trusted fixes with truth: no floor, said so
        print(f"range_robust_eval: {rec.name}: no position floor ({err})", file=sys.stderr)
        return cal
    return dataclasses.replace(cal, position_sigma=floor.sigma_m if floor.sigma_m > 0 else None)


def evaluate_run(
    root: Path,
    run: str,
    seed: int = 0,
    calib_split: float = 0.5,
    max_windows: int | None = None,
    methods=None,
    position_floor: bool = True,
    calib_half: str = "first",
) -> list[dict]:
    """Rows (one per protocol x method x half) for one STAR-loc UWB run."""
    from autotight_ros.bags.convert_starloc import convert_starloc
    from autotight_ros.calibration.range_noise import calibrate_ranges

    rec = convert_starloc(root, run, kinds=["uwb"])
    column = rec.info.get("range_column", "range")
    heard = sorted({r.anchor_id for r in rec.ranges} & set(rec.anchors.ids.tolist()))
    t0, t1 = rec.ranges[0].stamp_ns, rec.ranges[-1].stamp_ns
    t_split = t0 + calib_split * (t1 - t0)
    if calib_half not in ("first", "second"):
        raise ValueError(f"calib_half must be 'first' or 'second', got {calib_half!r}")
    second = calib_half == "second"  # calibrate on the second half, score the first
    first = [s for s in rec.ranges if (s.stamp_ns > t_split) == second]
    unseen = "1st half (unseen)" if second else "2nd half (unseen)"
    noise = calibrate_ranges(rec.anchors, [s.anchor_id for s in first], [s.range for s in first])
    cal = noise.calibration()
    if position_floor:  # fitted against the mocap tag position of the first half only
        cal = with_position_floor(rec, first, cal)
    floor_m = float(cal.position_sigma or 0.0)
    height = None
    try:  # the declared tag height of the calibration half (calibration/range_tag_height.py)
        from autotight_ros.calibration.range_tag_height import declared_tag_height

        height = declared_tag_height([s.gt_position[2] for s in first if s.gt_position is not None])
    except ValueError as err:
        print(f"range_robust_eval: {run}: no tag height ({err})", file=sys.stderr)
    rng = np.random.default_rng(seed)
    protocols = {"all": np.array(heard)}
    if len(heard) > 4:
        protocols["paper (4)"] = np.sort(rng.choice(np.array(heard), 4, replace=False))
    makers: dict[str, Callable] = {
        "package": lambda: _package(rec.anchors, False, None),
        "package_robust": lambda: _package(rec.anchors, True, None),
        "package+calib": lambda: _package(rec.anchors, False, cal),
        "package_robust+calib": lambda: _package(rec.anchors, True, cal),
        "package_robust+influence": lambda: _package(rec.anchors, True, None, True),
        "package_robust+calib+influence": lambda: _package(rec.anchors, True, cal, True),
        # node defaults with a declared tag height: influence_gate auto (on with calibration)
        "package_robust+height": lambda: _package(rec.anchors, True, None, False, height),
        "package_robust+calib+height": lambda: _package(rec.anchors, True, cal, True, height),
        # the peers without calibration: the fair comparison of the node without a file
        "scipy_linear": lambda: _scipy(rec.anchors, "linear", None),
        "scipy_soft_l1": lambda: _scipy(rec.anchors, "soft_l1", None),
        "scipy_cauchy": lambda: _scipy(rec.anchors, "cauchy", None),
        "ransac_anchors": lambda: _ransac(rec.anchors, None),
        "scipy_linear+calib": lambda: _scipy(rec.anchors, "linear", cal),
        "scipy_soft_l1+calib": lambda: _scipy(rec.anchors, "soft_l1", cal),
        "scipy_cauchy+calib": lambda: _scipy(rec.anchors, "cauchy", cal),
        "ransac_anchors+calib": lambda: _ransac(rec.anchors, cal),
    }
    if methods:
        makers = {k: v for k, v in makers.items() if k in methods}
    rows = []
    for proto, ids in protocols.items():
        wins = node_windows(rec, ids)[:max_windows]
        wins = [w for w in wins if rec.gt_tag_position_at(w[0]) is not None]
        for name, make in makers.items():
            solve = make()
            halves: dict[str, list] = {"whole run": [], unseen: []}
            for stamp, wid, r, var in wins:
                gt = rec.gt_tag_position_at(stamp)
                x, cov, cert, trusted, ms, e = solve(wid, r, _sigmas(var, 0.1))
                err = float(np.linalg.norm(x - gt)) if x is not None else math.nan
                inside = None
                if cov is not None and x is not None:
                    try:
                        d = x - gt
                        inside = bool(d @ np.linalg.solve(cov, d) <= ELLIPSE_99)
                    except np.linalg.LinAlgError:
                        inside = False
                n_out = len(e.outlier_ids) if e is not None else 0
                o = (err, cert, trusted, inside, ms, getattr(e, "robust", ""), n_out)
                halves["whole run"].append(o)
                if (stamp > t_split) != second:
                    halves[unseen].append(o)
            for half, out in halves.items():
                row = {
                    "run": run,
                    "ranges": column,
                    "protocol": proto,
                    "anchors": len(ids),
                    "part": half,
                    "method": name,
                    "position_floor_m": floor_m if "calib" in name else 0.0,
                }
                row.update(summarise(out))
                rows.append(row)
    return rows


COLS = (
    "run",
    "ranges",
    "protocol",
    "anchors",
    "part",
    "method",
    "windows",
    "percent_trusted",
    "rmse_trusted_m",
    "median_trusted_m",
    "max_trusted_m",
    "trusted_over_1m",
    "ellipse99_coverage",
    "p50_ms",
    "percent_consensus_outliers",
    "position_floor_m",
)


def markdown(rows: list[dict]) -> str:
    def fmt(v):
        return f"{v:.3g}" if isinstance(v, float) else str(v)

    head = "| " + " | ".join(COLS) + " |\n|" + "---|" * len(COLS) + "\n"
    return head + "".join("| " + " | ".join(fmt(r.get(c, "")) for c in COLS) + " |\n" for r in rows)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="range_robust_eval", description=__doc__.split("\n\n")[0])
    p.add_argument("--datasets", type=Path, default=Path("../shared/datasets"))
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--runs", nargs="*", default=list(RUNS))
    p.add_argument("--max-windows", type=int, default=None)
    p.add_argument("--methods", nargs="*", default=None)
    p.add_argument(
        "--calib-half",
        choices=("first", "second"),
        default="first",
        help="half of each run the calibration (and position floor) is fitted on",
    )
    p.add_argument(
        "--no-position-floor", action="store_true", help="no position floor (main's covariance)"
    )
    args = p.parse_args(argv)
    root = args.datasets / "starloc"
    if not root.is_dir():
        print(f"range_robust_eval: no STAR-loc data under {root}", file=sys.stderr)
        return 1
    rows = []
    for run in args.runs:
        rows += evaluate_run(
            root,
            run,
            max_windows=args.max_windows,
            methods=args.methods,
            position_floor=not args.no_position_floor,
            calib_half=args.calib_half,
        )
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "range_robust.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (args.out / "range_robust.md").write_text(markdown(rows))
    (args.out / "range_robust.json").write_text(json.dumps(rows, indent=1, default=float))
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
