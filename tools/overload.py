#!/usr/bin/env python3
"""Overload of ``stereo_localizer``: keypoints at 10x the sustainable rate for ``--seconds``.

The measurement is ``benchmarks/overload.py`` (also the ``node_overload`` key of
``python -m benchmarks.run``); this CLI writes its full record as JSON with pass/fail of the
bounds (``--rss-growth-mb``, ``--latency-bound-ms``). Usage: ``tools/overload.py --seconds 30
--out overload.json``; ``--quick`` = 3 s smoke run. Exit status 0 when every bound held.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random().randint(1, 100)))

from autotight_ros.nodes.executors import DEFAULT_EXECUTOR, EXECUTORS
from benchmarks.overload import run


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="measured overload duration")
    ap.add_argument("--quick", action="store_true", help="3 s smoke run")
    ap.add_argument("--factor", type=float, default=10.0, help="publish rate / sustainable rate")
    ap.add_argument(
        "--rss-growth-mb",
        type=float,
        default=20.0,
        help="largest acceptable RSS growth (last third vs first third of the run)",
    )
    ap.add_argument(
        "--latency-bound-ms",
        type=float,
        default=250.0,
        help="largest acceptable input-stamp -> certificate latency",
    )
    ap.add_argument(
        "--no-tracemalloc",
        action="store_true",
        help="skip the Python heap samples (tracemalloc slows every allocation)",
    )
    ap.add_argument(
        "--executor",
        choices=EXECUTORS,
        default=DEFAULT_EXECUTOR,
        help="executor spinning the node and the probe (default: the shipped one)",
    )
    ap.add_argument(
        "--publish-hz",
        type=float,
        default=None,
        help="fixed input rate [Hz] instead of --factor x the sustainable rate",
    )
    ap.add_argument(
        "--reference",
        action="store_true",
        help="the node on its reference paths (benchmarks.profile_node --callback-ab), for A/B",
    )
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    seconds = 3.0 if args.quick else args.seconds
    if not seconds > 0 or not args.factor > 0 or not (args.publish_hz or 1.0) > 0:
        ap.error("--seconds, --factor and --publish-hz must be > 0")
    from contextlib import nullcontext

    from benchmarks.profile_node import reference_paths

    with reference_paths() if args.reference else nullcontext():
        result = run(
            seconds,
            args.factor,
            args.rss_growth_mb,
            args.latency_bound_ms,
            trace_heap=not args.no_tracemalloc,
            executor=args.executor,
            publish_hz=args.publish_hz,
        )
    result["reference_paths"] = bool(args.reference)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    brief = {k: v for k, v in result.items() if k != "samples"}
    print(json.dumps(brief, indent=1))
    return 0 if all(v for k, v in result["bounds"].items() if isinstance(v, bool)) else 1


if __name__ == "__main__":
    sys.exit(main())
