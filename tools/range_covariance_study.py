"""Why range ellipses under-cover, and what a height band would give (docs/range-robust.md 4, 7).

    python tools/range_covariance_study.py --datasets ../shared/datasets \
        --out tools/results/range_covariance_study.json

Per STAR-loc UWB run, windows as the range node groups them, every anchor heard, calibration
(bias, sigma) from the first half without a position floor, robust front end: for the trusted
fixes, the inlier chi-square per dof, the mean error per half, the 99 % ellipse coverage with the
truth shifted in time (-150..+50 ms) and with the mean error removed; for every fix, the spread of
z, its 1-sigma, the mirror twin's z (from the reason), and the share a height band
``[z_lo, z_hi]`` around the truth would keep (fix inside, twin outside) with its errors.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

CHI2_3_99 = 11.344866730144373
TWIN = re.compile(r"twin [-0-9.e+]+ at \[([^\]]+)\]")


def study(root: Path, run: str, band: tuple[float, float]) -> dict:
    from autotight_ros.bags.convert_starloc import convert_starloc
    from autotight_ros.bags.range_robust_eval import _package, _sigmas, node_windows
    from autotight_ros.calibration.range_noise import calibrate_ranges

    rec = convert_starloc(root, run, kinds=["uwb"])
    heard = sorted({r.anchor_id for r in rec.ranges} & set(rec.anchors.ids.tolist()))
    t0, t1 = rec.ranges[0].stamp_ns, rec.ranges[-1].stamp_ns
    ts = t0 + 0.5 * (t1 - t0)
    first = [s for s in rec.ranges if s.stamp_ns <= ts]
    noise = calibrate_ranges(rec.anchors, [s.anchor_id for s in first], [s.range for s in first])
    solve = _package(rec.anchors, True, noise.calibration())
    fixes = []
    for stamp, wid, r, var in node_windows(rec, np.array(heard)):
        gt = rec.gt_tag_position_at(stamp)
        if gt is None:
            continue
        x, cov, _, trusted, _, e = solve(wid, r, _sigmas(var, 0.1))
        if x is None or cov is None:
            continue
        m = TWIN.search(e.reason or "")
        twin_z = float(m.group(1).split(",")[2]) if m else np.nan
        fixes.append((stamp, x, cov, trusted, gt, e.chi2 / max(e.chi2_dof, 1), twin_z))
    tr = [f for f in fixes if f[3]]
    out: dict = {"run": run, "windows": len(fixes), "trusted": len(tr)}
    if len(tr) >= 10:
        d = np.array([f[1] - f[4] for f in tr])
        h2 = np.array([f[0] > ts for f in tr])

        def coverage(dd):
            return float(
                np.mean([v @ np.linalg.solve(f[2], v) <= CHI2_3_99 for v, f in zip(dd, tr)])
            )

        shifted = {}
        for lag_ms in (-150, -100, -50, -25, 0, 25, 50):
            g = [rec.gt_tag_position_at(f[0] + lag_ms * 1_000_000) for f in tr]
            ok = [k for k, v in enumerate(g) if v is not None]
            dd = np.array([tr[k][1] - g[k] for k in ok])
            shifted[str(lag_ms)] = float(
                np.mean([v @ np.linalg.solve(tr[k][2], v) <= CHI2_3_99 for v, k in zip(dd, ok)])
            )
        out.update(
            chi2_per_dof_median=float(np.median([f[5] for f in tr])),
            mean_error_m=d.mean(0).round(4).tolist(),
            mean_error_first_half_m=d[~h2].mean(0).round(4).tolist(),
            mean_error_second_half_m=d[h2].mean(0).round(4).tolist(),
            std_error_m=d.std(0).round(4).tolist(),
            coverage99=coverage(d),
            coverage99_mean_removed=coverage(d - d.mean(0)),
            coverage99_truth_shift_ms=shifted,
        )
    z = np.array([f[1][2] for f in fixes])
    gz = np.array([f[4][2] for f in fixes])
    sz = np.array([np.sqrt(f[2][2, 2]) for f in fixes])
    tz = np.array([f[6] for f in fixes])
    err = np.array([np.linalg.norm(f[1] - f[4]) for f in fixes])
    exy = np.array([np.linalg.norm(f[1][:2] - f[4][:2]) for f in fixes])
    lo, hi = band
    keep = (z >= lo) & (z <= hi) & ~((tz >= lo) & (tz <= hi))
    out.update(
        truth_z_range=[float(gz.min()), float(gz.max())],
        fix_z_p0_p50_p100=np.percentile(z, [0, 50, 100]).round(3).tolist(),
        sigma_z_p5_p50_p95=np.percentile(sz, [5, 50, 95]).round(3).tolist(),
        mirror_ambiguous=float(np.mean(np.isfinite(tz))),
        error_xy_p50_p95=np.percentile(exy, [50, 95]).round(3).tolist(),
        band=list(band),
        band_keeps=float(keep.mean()),
        band_error_p50_max=(
            [float(np.median(err[keep])), float(err[keep].max())] if keep.any() else None
        ),
    )
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--datasets", type=Path, default=Path("../shared/datasets"))
    p.add_argument("--runs", nargs="*", default=["loop-2d-fast_s1", "loop-2d_s5"])
    p.add_argument("--band", nargs=2, type=float, default=[1.8, 2.5])
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args(argv)
    res = [study(a.datasets / "starloc", run, tuple(a.band)) for run in a.runs]
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(res, indent=1))
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
