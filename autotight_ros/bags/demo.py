"""``python -m autotight_ros.bags.demo --out DIR`` (``make demo``): simulate, replay, report.

Simulates a noisy stereo + UWB recording (no data download), replays it through the stereo and
the range node (with ``--local-inits`` random local starts per pose) and prints one table.
Kernels missing from the kernel cache (a first run) are compiled in background processes
(``estimators.precompile``) while the recording is simulated; each node is replayed as soon as
its kernels are in (docs/robot.md, "First run").
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

from autotight_ros.estimators.precompile import GROUPS, Background, missing_groups

from .mcap_io import write_recording
from .replay import ReplayError, ReplayOptions, replay
from .report import markdown, row
from .simulate import SimulationConfig, simulate

#: what the demo writes into --out; an existing --out holding anything else is not removed
DEMO_OUTPUTS = ("sim.mcap", "results.md", "stereo", "range")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="autotight-demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("out/demo"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-frames", type=int, default=60)
    p.add_argument("--local-inits", type=int, default=5)
    p.add_argument("--quiet", action="store_true")
    p.add_argument(
        "--jobs",
        type=int,
        default=0,
        help="processes that compile the kernels missing from the cache beside the simulation "
        "(default 0: the CPU count; none start when the cache holds them)",
    )
    args = p.parse_args(argv)
    t0 = time.monotonic()
    out = args.out
    if out.exists():
        foreign = sorted(p.name for p in out.iterdir()) if out.is_dir() else [out.name]
        foreign = [n for n in foreign if n not in DEMO_OUTPUTS]
        if foreign or out.is_symlink():
            print(
                f"demo: error: --out {out} exists and holds {foreign[:5] or 'a link'} that the "
                "demo did not write; not removing it (choose another --out)",
                file=sys.stderr,
            )
            return 1
        shutil.rmtree(out)
    out.mkdir(parents=True)
    compiling = _start_compile(args.jobs, args.quiet)
    try:
        return _run(args, out, t0, compiling)
    finally:
        if compiling is not None:
            compiling.close()


def _start_compile(jobs: int, quiet: bool) -> Background | None:
    """Background compile of the kernel groups the two nodes need and the cache lacks."""
    missing = missing_groups(("stereo", "range"))
    if not missing:
        return None
    if not quiet:
        print(f"compiling kernels ({', '.join(missing)}) beside the simulation (first run)")
    return Background(missing, jobs=jobs)


def _run(args, out: Path, t0: float, compiling: Background | None) -> int:
    bag = write_recording(
        simulate(SimulationConfig(seed=args.seed, n_frames=args.n_frames)), out / "sim.mcap"
    )
    print(f"simulated {bag}")
    rows = []
    reported: set[str] = set()
    try:
        for node in ("stereo", "range"):
            if compiling is not None:  # this node's kernels, compiled in the background
                for g, wall, cpu, _ in compiling.wait(GROUPS[node]):
                    if not args.quiet and g not in reported:
                        print(f"kernels {g}: {wall:.1f} s ({cpu:.1f} s CPU)")
                    reported.add(g)
            s = replay(
                bag,
                out / node,
                ReplayOptions(
                    node=node, seed=args.seed, local_inits=args.local_inits, progress=not args.quiet
                ),
            )
            rows.append(row("simulation", s))
    except ReplayError as err:
        print(f"demo: error: {err}", file=sys.stderr)
        return 1
    table = markdown(rows)
    (out / "results.md").write_text(table)
    from autotight_ros.nodes.entry import write_help_cache

    write_help_cache(only_missing=True)  # a first run's nodes answer --help from the cache
    print(table)
    print(
        f"outputs: {out / 'sim.mcap'}, {out / 'results.md'}, and per node {out / 'stereo'}/ and "
        f"{out / 'range'}/ (poses.csv, outputs.mcap, *.png, summary.json); "
        f"{time.monotonic() - t0:.1f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
