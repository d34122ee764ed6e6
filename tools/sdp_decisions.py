#!/usr/bin/env python3
"""Same SDP-route decisions in this tree as in a reference commit (``strategy="sdp"``).

Runs ``WahbaEstimator`` and ``RangeOnlyEstimator`` with ``EstimatorConfig(strategy="sdp")``
through their public API only on fixed poses (``benchmarks.instances``: Wahba with 10, 20 and 50
landmarks at noise 1; Wahba with 4 landmarks at 3x the noise, where some are not certified;
range-only with 4, 6 and 10 anchors), for this tree and for
``--commit`` (its ``autotight_ros`` extracted by ``benchmarks.profile_ours``'s ``--ab`` helper,
own kernel cache) in the same process, and compares per pose: status, certified flag, method,
published cost (1e-6 relative) and the radii (1e-6 relative, both infinite counts as equal),
and prints the largest relative difference of each (0: bitwise the same numbers).
Also times both trees pose by pose, alternating which goes first (p50 per kind).
Prints the counts; ``--out`` writes them as JSON; exit 1 on any differing decision.

Usage: ``tools/sdp_decisions.py --commit 8f0d86c [--n 1000] [--out FILE]``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from autotight_ros.problems.wahba import simulate_stereo
from benchmarks.instances import range_instances, stereo_instances

REL = 1e-6


def _poses(n: int) -> list[tuple[str, object]]:
    """(kind, measurements) for ``n`` poses: 50 % Wahba, 20 % hard Wahba, 30 % range-only."""
    out: list[tuple[str, object]] = []
    n_w, n_h = n // 2, n // 5
    for k, landmarks in enumerate((10, 20, 50)):
        for inst in stereo_instances(11 + k, n_w // 3 + (k < n_w % 3), landmarks):
            out.append(("wahba", inst.meas))
    rng = np.random.default_rng(17)
    for _ in range(n_h):
        out.append(("wahba", simulate_stereo(rng, noise=3.0, n_landmarks=4)[1]))
    n_r = n - len(out)
    for k, anchors in enumerate((4, 6, 10)):
        for rinst in range_instances(21 + k, n_r // 3 + (k < n_r % 3), anchors):
            out.append(("range", rinst.meas))
    return out


def _row(est: Any) -> dict:
    radius = est.radius_pos_m
    return {
        "status": str(est.status),
        "certified": bool(est.certified),
        "method": str(est.method),
        "cost": float(est.cost) if est.cost is not None else math.nan,
        "radius_pos_m": float(radius) if radius is not None else math.nan,
        "radius_rot_deg": float(est.radius_rot_deg) if est.radius_rot_deg is not None else math.nan,
    }


def _close(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    if math.isinf(a) or math.isinf(b):
        return a == b
    return abs(a - b) <= REL * max(abs(a), abs(b), 1e-12)


def _rel(a: float, b: float) -> float:
    """|a - b| / max(|a|, |b|) (0 when equal, both NaN or the same infinity)."""
    if a == b or (math.isnan(a) and math.isnan(b)):
        return 0.0
    if not (math.isfinite(a) and math.isfinite(b)):
        return math.inf
    return abs(a - b) / max(abs(a), abs(b))


def _estimators(module: Any) -> dict:
    cfg = module.EstimatorConfig(strategy="sdp")
    return {"wahba": module.WahbaEstimator(cfg), "range": module.RangeOnlyEstimator(cfg)}


def compare(commit: str, n: int, where: str) -> dict:
    from benchmarks.profile_ours import _reference_package

    sys.path.insert(0, _reference_package(commit, where))
    ref = _estimators(importlib.import_module("autotight_ros_ref.estimators"))
    cur = _estimators(importlib.import_module("autotight_ros.estimators"))
    counts = {
        "poses": 0,
        "status_or_certified_or_method": 0,
        "cost": 0,
        "radius": 0,
        "certified_cur": 0,
    }
    examples: list[dict] = []
    max_rel = {"cost": 0.0, "radius_pos_m": 0.0, "radius_rot_deg": 0.0}
    ms: dict[str, dict[str, list[float]]] = {k: {"cur": [], "ref": []} for k in cur}
    for i, (kind, meas) in enumerate(_poses(n)):
        got = {}
        for tree in ("cur", "ref") if i % 2 else ("ref", "cur"):  # interleaved, alternating
            t0 = time.perf_counter()
            got[tree] = (cur if tree == "cur" else ref)[kind].estimate(meas)
            ms[kind][tree].append((time.perf_counter() - t0) * 1e3)
        a, b = _row(got["cur"]), _row(got["ref"])
        counts["poses"] += 1
        for key in max_rel:
            max_rel[key] = max(max_rel[key], _rel(a[key], b[key]))
        counts["certified_cur"] += a["certified"]
        diff = []
        if (a["status"], a["certified"], a["method"]) != (b["status"], b["certified"], b["method"]):
            counts["status_or_certified_or_method"] += 1
            diff.append("decision")
        if not _close(a["cost"], b["cost"]):
            counts["cost"] += 1
            diff.append("cost")
        if not (
            _close(a["radius_pos_m"], b["radius_pos_m"])
            and _close(a["radius_rot_deg"], b["radius_rot_deg"])
        ):
            counts["radius"] += 1
            diff.append("radius")
        if diff and len(examples) < 10:
            examples.append({"kind": kind, "differs": diff, "current": a, "reference": b})
    p50 = {
        kind: {tree: float(np.median(v)) for tree, v in trees.items()} for kind, trees in ms.items()
    }
    return {
        "commit": commit,
        "counts": counts,
        "max_rel_diff": max_rel,
        "p50_ms": p50,
        "examples": examples,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--commit", required=True)
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--ab-dir", default="/tmp/autotight_ab", help="where COMMIT's package lives")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    result = compare(args.commit, args.n, args.ab_dir)
    c = result["counts"]
    print(
        f"strategy sdp, {c['poses']} poses, this tree vs {args.commit}: "
        f"{c['status_or_certified_or_method']} differing decisions, {c['cost']} costs and "
        f"{c['radius']} radii beyond {REL:g} relative; certified {c['certified_cur']}"
    )
    print(
        "  max relative difference: "
        + ", ".join(f"{k} {v:.3g}" for k, v in result["max_rel_diff"].items())
    )
    for kind, p in result["p50_ms"].items():
        print(
            f"  {kind}: p50 {p['cur']:.4f} ms this tree, {p['ref']:.4f} ms at {args.commit} "
            f"(ratio {p['cur'] / p['ref']:.3f}; every pose, first calls included)"
        )
    for ex in result["examples"]:
        print(" ", json.dumps(ex))
    if args.out:
        args.out.write_text(json.dumps(result, indent=2))
    bad = c["status_or_certified_or_method"] + c["cost"] + c["radius"]
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
