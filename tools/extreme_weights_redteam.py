#!/usr/bin/env python3
"""Red team of the certified lower bound under extreme weights, with an oracle of its own.

Families (seeded): range-only with per-range sigmas log-uniform over a span of 8, 10 or 12
orders of magnitude in the weights (w ~ 1/sigma^2), anchors in general position or coplanar
(a ceiling), and matrix-weighted Wahba with isotropic or anisotropic weights spanning 8 to 19
orders, landmarks in general position or coplanar. Every problem goes through every strategy
(range: z and y lifting x local_certify / sdp / local_certify without SDP fallback, primary
and template constraints; Wahba: local_certify / sdp / no fallback / eps-SDP first).

Oracle and families: ``autotight_ros.validation.extreme_weights`` (plain numpy + scipy; the
package is imported there only to run the estimators under test); this file is its command
line. Its own cost (weighted eq 26 of paper 000 with w = 1 / (4 sigma^2 (d^2 + sigma^2)); paper
001 eq 18 e^T W e), a grid (range: positions; Wahba: rotations with the weighted least-squares
translation) and multi-start Levenberg-Marquardt (scipy.optimize.least_squares, method "lm"),
the published estimate being one more start, so the oracle's optimum f* is never above the cost
of the published pose.

Checked for every certified answer (stated precision REL_TOL, ABS_TOL):
- ``bound``: dual_cost <= f* (1 + REL_TOL) + ABS_TOL (the lower bound holds);
- ``cost``: |cost - f(published pose)| <= REL_TOL f + ABS_TOL (published cost = cost of the pose);
- ``radius``: the oracle's minimiser lies within radius_pos_m (+1e-6 m) of the estimate.
Writes JSON (``--out``, default tools/results/extreme_weights_redteam.json).

Usage: ``tools/extreme_weights_redteam.py [--n 12] [--seed 0] [--out PATH]``: n problems per
family; 8 families.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from autotight_ros.validation.extreme_weights import (
    ABS_TOL,
    RADIUS_TOL_M,
    REL_TOL,
    run,
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=12, help="problems per family")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).resolve().parent / "results" / "extreme_weights_redteam.json",
    )
    args = ap.parse_args(argv)
    t0 = time.time()
    res = run(args.n, args.seed)
    res["command"] = "tools/extreme_weights_redteam.py " + " ".join(
        sys.argv[1:] if argv is None else argv
    )
    res["precision"] = {"rel": REL_TOL, "abs": ABS_TOL, "radius_m": RADIUS_TOL_M}
    res["seconds"] = round(time.time() - t0, 1)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=1, default=float) + "\n")
    t = res["total"]
    print(
        f"{t['problems']} problems, {t['decisions']} decisions, {t['certified']} certified: "
        f"{t['bound']} bound above f*, {t['cost']} cost mismatches, {t['radius']} radius misses "
        f"({res['seconds']} s) -> {args.out}"
    )
    return 1 if (t["bound"] or t["cost"] or t["radius"]) else 0


if __name__ == "__main__":
    sys.exit(main())
