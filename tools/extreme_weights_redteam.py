#!/usr/bin/env python3
"""Red team of the certified lower bound under extreme weights, with an oracle of its own: the
command line of ``autotight_ros.validation.extreme_weights``, whose docstring gives the families,
the oracle (no code shared with the estimators) and the checks (bound, cost, radius).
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
