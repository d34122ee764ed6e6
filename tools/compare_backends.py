#!/usr/bin/env python3
"""Same decisions before and after a change of the numeric core.

The per-pose formulas have one implementation (the compiled kernels, docs/ARCHITECTURE.md "One
home per formula"), so there is only one execution mode and nothing to compare between modes.
This tool instead compares the current tree against a *reference run* (e.g. the same command on
an earlier commit): it runs tools/soundness_at_scale.py (estimator pass only) on the same
problems (same ``--n``, same ``--seed``) and compares, per problem and estimator, the status and
the certified flag (and the re-evaluated cost to 1e-6 relative) with the reference's
``--details`` file. With ``--decisions-ref`` it also compares test/backend_decisions.py's fixed
problem set (status, certified, method). Writes a JSON summary; exit 1 on any differing decision
or false certificate.

Usage: ``tools/compare_backends.py --n 10000 --ref REF.jsonl --out cmp.json [--workers 2]
[--keep DIR] [--decisions-ref REF_DECISIONS.json]``. Without ``--ref`` it reports "only one
mode" and, with ``--keep DIR``, writes this tree's details there to serve as a later reference.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ONLY_ONE_MODE = "only one mode: the compiled kernels are the one implementation"


def _run(n: int, seed: int, workers: int, tmp: Path) -> tuple[list[dict], dict]:
    details, summary = tmp / "current.jsonl", tmp / "current.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    subprocess.run(
        [
            sys.executable,
            str(ROOT / "tools" / "soundness_at_scale.py"),
            "--n",
            str(n),
            "--seed",
            str(seed),
            "--workers",
            str(workers),
            "--node-n",
            "0",
            "--out",
            str(summary),
            "--details",
            str(details),
        ],
        env=env,
        check=False,
        cwd=ROOT,
    )
    rows = [json.loads(line) for line in details.read_text().splitlines()]
    return rows, json.loads(summary.read_text())


def compare(ref: list[dict], got: list[dict]) -> dict:
    """Counts of compared decisions and the differing ones (first 50)."""
    diffs: list[dict] = []
    compared, cost_diffs = 0, 0
    worst = {"cost": 0.0, "radius_pos_m": 0.0, "radius_rot_deg": 0.0}
    got_by_index = {r["index"]: r for r in got}
    for r in ref:
        g = got_by_index.get(r["index"])
        for name, o in r["outcomes"].items():
            q = None if g is None else g["outcomes"].get(name)
            compared += 1
            if q is None or (o["status"], o["certified"]) != (q["status"], q["certified"]):
                diffs.append({"index": r["index"], "estimator": name, "reference": o, "current": q})
                continue
            for key in worst:  # published numbers of the same decision: relative difference
                a, b = o.get(key, math.nan), q.get(key, math.nan)
                if math.isfinite(a) and math.isfinite(b) and a != b:
                    worst[key] = max(worst[key], abs(a - b) / max(abs(a), abs(b)))
            if (
                math.isfinite(o["cost"])
                and math.isfinite(q["cost"])
                and abs(o["cost"] - q["cost"]) > 1e-6 * max(1.0, abs(o["cost"]))
            ):
                cost_diffs += 1
    return {
        "decisions_compared": compared,
        "differing_decisions": len(diffs),
        "differing_costs_over_1e-6_rel": cost_diffs,
        "max_relative_difference": worst,
        "examples": diffs[:50],
    }


def compare_fixed_set(ref_path: Path) -> dict:
    """test/backend_decisions.py on this tree against its output in ``ref_path``."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run(
        [sys.executable, str(ROOT / "test" / "backend_decisions.py")],
        env=env,
        check=True,
        capture_output=True,
        text=True,
        cwd=ROOT,
    ).stdout
    ref, got = json.loads(ref_path.read_text())["rows"], json.loads(out)["rows"]
    keys = ("strategy", "fallback", "status", "certified", "method")
    diffs = [
        {"reference": a, "current": b}
        for a, b in zip(ref, got)
        if tuple(a[k] for k in keys) != tuple(b[k] for k in keys)
    ]
    return {
        "rows_compared": min(len(ref), len(got)),
        "same_length": len(ref) == len(got),
        "differing_rows": len(diffs),
        "examples": diffs[:20],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument(
        "--ref",
        type=Path,
        default=None,
        help="soundness_at_scale --details file of the reference run (same --n, --seed)",
    )
    ap.add_argument(
        "--decisions-ref",
        type=Path,
        default=None,
        help="test/backend_decisions.py output of the reference tree",
    )
    ap.add_argument(
        "--keep",
        type=Path,
        default=None,
        help="keep this run's soundness_at_scale --details / --out files here "
        "(current.jsonl, current.json)",
    )
    args = ap.parse_args(argv)
    started = time.perf_counter()
    out: dict = {"modes": ["numba"], "note": ONLY_ONE_MODE, "n_problems": args.n, "seed": args.seed}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp) if args.keep is None else args.keep
        work.mkdir(parents=True, exist_ok=True)
        if args.ref is not None or args.keep is not None:
            got, summary = _run(args.n, args.seed, args.workers, work)
            out["false_certificates"] = summary["false_certificates"]
            out["wall_s"] = summary["wall_s"]
            if args.ref is not None:
                ref = [json.loads(line) for line in args.ref.read_text().splitlines()]
                out.update(compare(ref, got))
    if args.decisions_ref is not None:
        out["fixed_set"] = compare_fixed_set(args.decisions_ref)
    out["wall_s_total"] = round(time.perf_counter() - started, 1)
    out["load_average_at_end"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2, default=float) + "\n")
    print(json.dumps({k: v for k, v in out.items() if k != "examples"}, indent=1, default=float))
    bad = (
        out.get("differing_decisions", 0)
        or out.get("false_certificates", 0)
        or out.get("fixed_set", {}).get("differing_rows", 0)
        or not out.get("fixed_set", {}).get("same_length", True)
    )
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
