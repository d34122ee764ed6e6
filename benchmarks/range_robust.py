"""Per-fix cost of the robust range-only fix beside the plain one, 8 anchors.

``python -m benchmarks.range_robust --out benchmarks/results [--n 300]`` writes
``range_robust.json``: p50 / p90 ms of ``RangeLocalizer.localize`` (plain), of
``RobustRangeLocalizer.localize`` on clean windows (no consensus needed) and on windows with 1-2
NLOS-like ranges (+0.5..2 m, consensus runs), of the fix with a declared tag height (d = 2,
``estimators/range_height.py``) on clean windows, and the share of trusted fixes of each.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def _windows(rng, n: int, n_anchors: int, outliers: tuple[int, int]):
    out = []
    for _ in range(n):
        A = np.column_stack(
            [
                rng.uniform(-4, 4, n_anchors),
                rng.uniform(-4, 4, n_anchors),
                rng.uniform(0.3, 3.0, n_anchors),
            ]
        )
        x = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(0.5, 2.0)])
        s = np.full(n_anchors, 0.05)
        r = np.linalg.norm(A - x, axis=1) + s * rng.normal(size=n_anchors)
        k = int(rng.integers(outliers[0], outliers[1] + 1))
        bad = rng.choice(n_anchors, k, replace=False)
        r[bad] += rng.uniform(0.5, 2.0, k)
        out.append((A, r, s, x))
    return out


def bench(n: int = 300, n_anchors: int = 8, seed: int = 0) -> dict:
    from autotight_ros.estimators import EstimatorConfig, RangeLocalizer
    from autotight_ros.estimators.range_robust import RobustRangeConfig, RobustRangeLocalizer
    from autotight_ros.types import PointMap

    rng = np.random.default_rng(seed)
    ids = np.arange(n_anchors)
    cases = {
        "plain_clean": ("plain", (0, 0)),
        "robust_clean": ("robust", (0, 0)),
        "plain_nlos_1_2": ("plain", (1, 2)),
        "robust_nlos_1_2": ("robust", (1, 2)),
        # a declared tag height (the true one, sigma 0.05 m): the d = 2 certified fix
        "height_clean": ("height", (0, 0)),
    }
    res = {}
    for name, (kind, outl) in cases.items():
        ms, trusted = [], 0
        for A, r, s, x in _windows(np.random.default_rng(seed + len(res)), n, n_anchors, outl):
            base = RangeLocalizer(PointMap(ids=ids, points=A), EstimatorConfig())
            loc = base if kind == "plain" else RobustRangeLocalizer(base)
            if kind == "height":
                loc = RobustRangeLocalizer(
                    base, RobustRangeConfig(tag_height_m=float(x[2]), tag_height_sigma_m=0.05)
                )
            loc.localize(ids, r, sigmas=s)  # warm (map-dependent set-up)
            t0 = time.perf_counter()
            e = loc.localize(ids, r, sigmas=s)
            ms.append((time.perf_counter() - t0) * 1e3)
            trusted += bool(e.trusted)
        res[name] = {
            "p50_ms": float(np.median(ms)),
            "p90_ms": float(np.percentile(ms, 90)),
            "percent_trusted": 100.0 * trusted / n,
            "n": n,
            "n_anchors": n_anchors,
        }
    del rng
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--n", type=int, default=300)
    a = p.parse_args(argv)
    from benchmarks import machine

    res = {
        "range_robust_ms": bench(a.n),
        "machine": machine.describe({"n": a.n}),
        "command": "python -m benchmarks.range_robust " + " ".join(argv or sys.argv[1:]),
    }
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "range_robust.json").write_text(json.dumps(res, indent=1))
    print(json.dumps(res["range_robust_ms"], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
