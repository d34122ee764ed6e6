#!/usr/bin/env python3
"""Certificate soundness at scale (``autotight_ros.validation.soundness``, issue 10): adversarial
families through every strategy, judged by an independent global-optimum oracle. Writes the counts
as JSON (and the table into the README with ``--readme``); exit status 1 when any certificate is
false.

Usage: ``tools/soundness_at_scale.py --n 10000 --out soundness.json [--workers 2] [--seed 0]
[--readme README.md]`` (``make soundness``).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Optional

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from autotight_ros.validation.soundness import markdown_table, run, write_readme  # noqa: E402


def main(argv: Optional[list[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=10000, help="number of problems (half Wahba, half range)")
    ap.add_argument("--out", type=Path, required=True, help="JSON file for the counts")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--details", type=Path, default=None,
                    help="optional JSON-lines file with every problem's outcomes")
    ap.add_argument("--failures", type=int, default=50,
                    help="how many false certificates to list in the JSON")
    ap.add_argument("--readme", type=Path, default=None,
                    help="write the table into this README between the soundness markers")
    args = ap.parse_args(argv)
    if args.n < 1:
        ap.error("--n must be >= 1")
    summary, results = run(args.n, args.seed, args.workers, progress=True)
    summary["command"] = "tools/soundness_at_scale.py " + " ".join(argv if argv is not None else sys.argv[1:])
    summary["false_examples"] = [r for r in results
                                 if any(o["false"] for o in r["outcomes"].values())][: args.failures]
    if args.details is not None:
        args.details.write_text("".join(json.dumps(r, default=float) + "\n" for r in results))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=2, default=float))
    if args.readme is not None:
        write_readme(args.readme, summary)
    print(markdown_table(summary))
    return 0 if summary["false_certificates"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
