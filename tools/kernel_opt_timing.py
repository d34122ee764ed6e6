#!/usr/bin/env python3
"""Per-pose CPU time of the compiled kernels as loaded from one kernel cache, so that caches
compiled at two LLVM levels (``precompile --opt``) can be compared on the same machine.

Usage: ``AUTOTIGHT_KERNEL_CACHE=<cache> python tools/kernel_opt_timing.py --label O1``; run it
for each cache, interleaved, a few times (the minimum over repeats is the least noisy figure on a
loaded machine). Prints one line: Wahba fused path (no initial pose), Wahba general path (initial
pose), range-only fix, Wahba SDP (interior point; ms CPU per call, minimum and median of the repeats).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def _cpu_ms(fn, items, repeats: int) -> tuple[float, float]:
    """(min, median) over ``repeats`` of the mean CPU ms of ``fn(item)`` over ``items``."""
    runs = []
    for _ in range(repeats):
        started = time.process_time()
        for item in items:
            fn(item)
        runs.append(1e3 * (time.process_time() - started) / len(items))
    return min(runs), float(np.median(runs))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--label", default="cache")
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)
    from autotight_ros.estimators.config import EstimatorConfig
    from autotight_ros.estimators.range_only import RangeOnlyEstimator
    from autotight_ros.estimators.wahba import WahbaEstimator
    from autotight_ros.problems.range_only import RangeOnlyLifter
    from autotight_ros.problems.wahba import simulate_stereo

    rng = np.random.default_rng(1)
    wahba = WahbaEstimator(EstimatorConfig())
    sdp = WahbaEstimator(EstimatorConfig(strategy="sdp"))  # the compiled interior point
    stereo = [simulate_stereo(rng, noise=1.0, n_landmarks=n) for n in (8, 12, 20) * 10]
    ranges = RangeOnlyEstimator(EstimatorConfig())
    lifter = RangeOnlyLifter(n_positions=1, lifting="z", d=3)
    fixes = [lifter.simulate(rng, noise=0.05, n_anchors=8)[1][0] for _ in range(30)]
    for gt, meas in stereo[:3]:  # load every kernel before the clock starts
        wahba.estimate(meas)
        wahba.estimate(meas, init=gt)
    ranges.estimate(fixes[0])
    sdp.estimate(stereo[0][1])
    rows = {
        "wahba fused": _cpu_ms(lambda s: wahba.estimate(s[1]), stereo, args.repeats),
        "wahba general": _cpu_ms(lambda s: wahba.estimate(s[1], init=s[0]), stereo, args.repeats),
        "range fix": _cpu_ms(ranges.estimate, fixes, args.repeats),
        "wahba sdp": _cpu_ms(lambda s: sdp.estimate(s[1]), stereo[:10], args.repeats),
    }
    cells = " | ".join(f"{k} {lo:.3f} / {med:.3f}" for k, (lo, med) in rows.items())
    print(f"{args.label}: ms CPU per call (min / median of {args.repeats}): {cells}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
