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
from collections.abc import Callable
from dataclasses import dataclass, field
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


#: rows of ``make bench`` (``ro_robust_latency_ms``): window set (NLOS ranges per window) ->
#: {row: localizer}; the rows of one set are timed interleaved on the same windows
SUITE_CASES: dict[tuple[int, int], dict[str, str]] = {
    (0, 0): {
        "ours_plain_clean": "plain",
        "ours_robust_clean": "robust",
        "ours_height_clean": "height",
    },
    (1, 2): {"ours_plain_nlos_1_2": "plain", "ours_robust_nlos_1_2": "robust"},
}
SUITE_ANCHORS = 8


@dataclass
class RobustInstance:
    """One window of :func:`_windows` with its localizers (built once, as a node keeps them)."""

    ids: np.ndarray
    ranges: np.ndarray
    sigmas: np.ndarray
    position_gt: np.ndarray
    localizers: dict = field(default_factory=dict)


def suite_instances(seed: int, n: int, outliers: tuple[int, int]) -> list[RobustInstance]:
    """``n`` windows of 8 anchors (``outliers`` NLOS ranges each) and their localizers."""
    from autotight_ros.estimators import EstimatorConfig, RangeLocalizer
    from autotight_ros.estimators.range_robust import RobustRangeConfig, RobustRangeLocalizer
    from autotight_ros.types import PointMap

    ids = np.arange(SUITE_ANCHORS)
    out = []
    for A, r, s, x in _windows(np.random.default_rng(seed), n, SUITE_ANCHORS, outliers):
        base = RangeLocalizer(PointMap(ids=ids, points=A), EstimatorConfig())
        height = RobustRangeConfig(tag_height_m=float(x[2]), tag_height_sigma_m=0.05)
        locs = {
            "plain": base,
            "robust": RobustRangeLocalizer(base),
            "height": RobustRangeLocalizer(base, height),
        }
        out.append(RobustInstance(ids, r, s, x, locs))
    return out


def _solve(kind: str) -> Callable[[RobustInstance], object]:
    def solve(inst: RobustInstance):
        est = inst.localizers[kind].localize(inst.ids, inst.ranges, sigmas=inst.sigmas)
        if est.position is None:
            raise RuntimeError(f"no fix: {est.status}: {est.reason}")
        return est

    return solve


def suite_case(cfg, log=print) -> dict:
    """``ro_robust_latency_ms.<row>`` of ``make bench``: p50/p95 [ms], median position error,
    certified and trusted shares of the plain fix, the robust fix (clean windows and windows
    with 1-2 NLOS ranges) and the declared-height fix, 8 anchors."""
    from .cases import measure_all, position_error

    out: dict = {}
    for j, (outl, rows) in enumerate(SUITE_CASES.items()):
        log(f"range robust fix, {SUITE_ANCHORS} anchors, {outl} NLOS, {cfg.range_instances} win.")
        insts = suite_instances(cfg.seed + 1000 + j, cfg.range_instances, outl)
        facs = {name: (lambda kind=kind: _solve(kind)) for name, kind in rows.items()}
        res = measure_all(facs, insts, cfg.range_plan, position_error, log)
        for name, kind in rows.items():
            entry = res[name]
            if isinstance(entry, dict) and "p50" in entry:
                solve = _solve(kind)
                trusted = []
                for inst in insts:
                    try:
                        trusted.append(bool(solve(inst).trusted))
                    except RuntimeError:
                        trusted.append(False)
                entry["trusted_frac"] = float(np.mean(trusted))
                entry["n_anchors"] = SUITE_ANCHORS
                entry["nlos_ranges"] = list(outl)
            out[name] = entry
    return out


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
