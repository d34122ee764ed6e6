"""Our ``local_certify`` against its peers, alternated pose by pose in one process.

``python benchmarks/peer_ratio.py [--calls N]`` times ``ours_local_certify`` (Wahba, 20
landmarks), ``gtsam_lm``, range-only ``local_certify`` (8 anchors) and ``minpack_leastsq`` on
the instances of ``make bench``, one pose of each in turn, and the faster CVXPY rebuild form
every 20th pose; it prints the p50 of each and the goal ratios of the speed issue. It imports
``benchmarks`` and ``autotight_ros`` from ``sys.path``, so the same file times an older tree:
``PYTHONPATH=OLD_TREE python benchmarks/peer_ratio.py`` (used for the release baseline in
docs/performance.md, old and new processes alternated).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from benchmarks import ours, peers_range, peers_wahba
from benchmarks.config import RANGE_HEADLINE_ANCHORS, WAHBA_LANDMARKS
from benchmarks.instances import range_instances, stereo_instances

CVXPY_EVERY = 20  # one CVXPY pose per this many poses of the others (it is ~100x slower)


def _p50_ms(samples: list[float]) -> float:
    return 1e3 * float(np.median(samples))


def peer_ratios(calls: int) -> str:
    """The p50 line and the ratio line (module docstring)."""
    wahba = stereo_instances(1, 20, WAHBA_LANDMARKS)
    ranges = range_instances(1, 20, RANGE_HEADLINE_ANCHORS)
    solvers: dict[str, tuple[Callable, list]] = {
        "ours_wahba": (ours.make_ours_wahba("local_certify"), wahba),
        "gtsam_lm": (peers_wahba.make_gtsam_lm(), wahba),
        "ours_range": (ours.make_ours_range("local_certify"), ranges),
        "minpack": (peers_range.make_minpack_leastsq(), ranges),
    }
    cvxpy = {form: peers_wahba.make_cvxpy_rebuild(form) for form in ("primal", "dual")}
    for solve, insts in solvers.values():  # warm-up (kernels loaded, first-call costs)
        for inst in insts:
            solve(inst)
    for solve in cvxpy.values():
        for inst in wahba[:3]:
            solve(inst)
    times: dict[str, list[float]] = {name: [] for name in solvers}
    cvx_times: dict[str, list[float]] = {form: [] for form in cvxpy}
    for k in range(calls):
        for name, (solve, insts) in solvers.items():
            inst = insts[k % len(insts)]
            t0 = time.perf_counter()
            solve(inst)
            times[name].append(time.perf_counter() - t0)
        if k % CVXPY_EVERY == 0:
            inst = wahba[(k // CVXPY_EVERY) % len(wahba)]
            for form, solve in cvxpy.items():
                t0 = time.perf_counter()
                solve(inst)
                cvx_times[form].append(time.perf_counter() - t0)
    p50 = {name: _p50_ms(v) for name, v in times.items()}
    cvx = min(_p50_ms(v) for v in cvx_times.values())
    return (
        " ".join(f"{name} {ms:.4f} ms" for name, ms in p50.items())
        + f" cvxpy_rebuild {cvx:.3f} ms\n"
        + f"wahba/gtsam {p50['ours_wahba'] / p50['gtsam_lm']:.3f}  "
        + f"cvxpy/ours {cvx / p50['ours_wahba']:.1f}  "
        + f"range/minpack {p50['ours_range'] / p50['minpack']:.3f}"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--calls", type=int, default=1500, help="poses per solver")
    args = parser.parse_args(argv)
    print(peer_ratios(args.calls))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
