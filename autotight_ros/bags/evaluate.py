"""``python -m autotight_ros.bags.evaluate --datasets DIR --out DIR`` (``make eval``).

Converts every run present under ``DIR`` (STAR-loc stereo and UWB runs, starrynight stereo) into
MCAP, replays each through its node with the paper 000 VII-B protocol (stereo: frames with more
than 4 landmarks, capped at ``--max-landmarks`` 8; range-only: 4 anchors drawn at random per run),
with ``--local-inits`` random local starts per pose, and prints one Markdown table (also written
to ``OUT/results.md``; per-run outputs in ``OUT/<run>-<node>/``).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Optional

from .mcap_io import write_recording
from .replay import ReplayError, ReplayOptions, replay
from .report import markdown, row


def jobs(datasets: Path, runs: Optional[list[str]] = None, time_offset="auto"):
    """(label, node, recording factory) for every run present."""
    from autotight_ros.datasets.starloc import available_runs

    out = []
    starloc = datasets / "starloc"
    if (starloc / "dataset_params.json").is_file():
        from .convert_starloc import convert_starloc

        for run, kinds in available_runs(starloc).items():
            for kind, node in (("stereo", "stereo"), ("uwb", "range")):
                if kind in kinds and (not runs or run in runs):
                    out.append((run, node, lambda run=run, kind=kind: convert_starloc(starloc, run, kinds=[kind],
                                                                                      time_offset=time_offset)))
    mat = datasets / "starrynight" / "dataset3.mat"
    if mat.is_file() and (not runs or "starrynight" in runs):
        from .convert_starrynight import convert_starrynight

        out.append(("starrynight", "stereo", lambda: convert_starrynight(mat)))
    return out


def main(argv: Optional[list[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="autotight-eval", description=__doc__.split("\n\n")[0])
    p.add_argument("--datasets", type=Path, default=Path("../shared/datasets"))
    p.add_argument("--out", type=Path, default=Path("out/eval"))
    p.add_argument("--runs", nargs="*", default=None, help="only these runs (names; 'starrynight')")
    p.add_argument("--local-inits", type=int, default=3)
    p.add_argument("--min-landmarks", type=int, default=5, help="paper 000: more than 4 landmarks")
    p.add_argument("--max-landmarks", type=int, default=8, help="paper 000: cap at 8 landmarks")
    p.add_argument("--anchors", type=int, default=4, help="paper 000: 4 anchors drawn at random")
    p.add_argument("--max-frames", type=int, default=None, help="at most N inputs per run")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="node parameter")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--no-peers", action="store_true", help="skip the side-by-side peers table (bags/peers.py)")
    p.add_argument("--no-time-offset", action="store_true", help="STAR-loc ground truth at the image stamps")
    args = p.parse_args(argv)
    if not args.datasets.is_dir():
        print(f"evaluate: error: datasets directory {args.datasets} does not exist", file=sys.stderr)
        return 1
    from .replay_cli import parse_param

    params = dict(parse_param(t) for t in args.param)
    todo = jobs(args.datasets, args.runs, None if args.no_time_offset else "auto")
    if not todo:
        print(f"evaluate: error: no STAR-loc or starrynight run found under {args.datasets}", file=sys.stderr)
        return 1
    args.out.mkdir(parents=True, exist_ok=True)
    rows, summaries, failures = [], {}, 0
    for label, node, make in todo:
        t0 = time.monotonic()
        bag = args.out / f"{label}-{node}.mcap"
        try:
            if bag.exists():
                bag.unlink()
            write_recording(make(), bag)
            s = replay(bag, args.out / f"{label}-{node}", ReplayOptions(
                node=node, seed=args.seed, local_inits=args.local_inits, min_landmarks=args.min_landmarks,
                max_landmarks=args.max_landmarks, n_anchors=args.anchors, max_frames=args.max_frames,
                parameters=params, progress=not args.quiet))
        except (ReplayError, ValueError, OSError) as err:
            print(f"evaluate: {label} ({node}) failed: {err}", file=sys.stderr)
            failures += 1
            continue
        rows.append(row(label, s))
        summaries[f"{label}-{node}"] = s
        print(f"{label} ({node}): {s['n_poses']} poses, {s['percent_certified']:.1f} % certified, "
              f"fp {s.get('fp', '-')}  [{time.monotonic() - t0:.0f} s]", file=sys.stderr)
    if not args.no_peers:
        from .peers_eval import run_peers, run_range_sources

        run_peers(args.out, [(label, node) for label, node, _ in todo], args.seed, args.max_frames)
        run_range_sources(args.out, args.datasets, [label for label, node, _ in todo if node == "range"],
                          args.seed, args.max_frames)
    table = markdown(rows)
    (args.out / "results.md").write_text(table)
    (args.out / "summaries.json").write_text(json.dumps(summaries, indent=1, default=str))
    print(table)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
