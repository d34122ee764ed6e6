#!/usr/bin/env python3
"""Certificate soundness at scale (autotight_ros.validation.soundness): no certified estimate may cost
more than the best solution found by anything. Writes the counts as JSON; exit status 1 when any
certificate is false.

Usage: ``tools/soundness_at_scale.py --n 10000 --out soundness.json [--workers 2] [--seed 0]``.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Optional

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from autotight_ros.validation.soundness import run  # noqa: E402


def main(argv: Optional[list[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=10000, help="number of problems (half Wahba, half range)")
    ap.add_argument("--out", type=Path, required=True, help="JSON file for the counts")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--details", type=Path, default=None,
                    help="optional JSON-lines file with every problem's outcomes")
    ap.add_argument("--failures", type=int, default=50,
                    help="how many false or far certificates to list in the JSON")
    args = ap.parse_args(argv)
    if args.n < 1:
        ap.error("--n must be >= 1")
    summary, results = run(args.n, args.seed, args.workers, progress=True)
    flagged = [r for r in results if any(o["false"] or o["far"] for o in r["outcomes"].values())]
    summary["flagged_examples"] = flagged[: args.failures]
    if args.details is not None:
        args.details.write_text("".join(json.dumps(r, default=float) + "\n" for r in results))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=2, default=float))
    print(json.dumps({k: summary[k] for k in ("n_problems", "false_certificates", "counts",
                                               "wall_s")}, indent=1))
    return 0 if summary["false_certificates"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
