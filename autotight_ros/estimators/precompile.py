"""``python -m autotight_ros.estimators.precompile [--nodes stereo range] [--jobs N] [--opt L]``:
compile (or load) the numba kernels the named nodes use (``make venv`` / ``make kernels``: both),
in parallel processes (one kernel group each: the fused and the general Wahba path, which share
most callees; the stereo triangulation; range-only; the SDP fallback's interior-point kernel), so
that later processes, including a colcon install of the same sources, only load them from
``kernels.backend.kernel_cache_dir()`` (keyed by source content, docs/performance.md).

The kernels compiled here use LLVM optimisation level ``--opt`` (``NUMBA_OPT``; default 1, or the
environment's ``NUMBA_OPT``): about 30 % less compile time than numba's default 3 for the same
per-pose time of the small dense kernels (docs/robot.md, "First run"). ``--profile`` prints, per
group, the kernels (numba dispatchers, numba's own library functions included) whose compile took
the most CPU, exclusive of the kernels they call (numba's ``numba:compile`` events)."""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from multiprocessing import get_context
from pathlib import Path
from typing import Any

#: kernel groups (functions of this module run in a worker) of each node
GROUPS = {"stereo": ("wahba", "front", "sdp"), "range": ("range", "sdp")}
#: LLVM level of the kernels compiled here (measured: docs/robot.md, "First run")
DEFAULT_OPT = 1
OPT_LEVELS = ("1", "2", "3", "max")
#: compile order: the stereo node's groups first (the demo replays the stereo node first), the
#: largest first (it sets the wall time); with 2 processes the Wahba group runs beside SDP,
#: triangulation, then range (docs/robot.md, "First run")
ORDER = ("wahba", "sdp", "front", "range")


def set_opt_level(level: str) -> None:
    """``NUMBA_OPT=level`` for this process (numba's config re-read when already imported) and
    the workers it spawns. The cache does not record the level: a kernel compiled once at any
    level is loaded as it is by every later process."""
    os.environ["NUMBA_OPT"] = level
    if "numba" in sys.modules:
        from numba.core import config

        config.reload_config()


class CompileProfile:
    """CPU seconds of each numba compile (``numba:compile`` events, nested: a kernel's compile
    includes those of the kernels it calls the first time), inclusive and exclusive."""

    def __init__(self) -> None:
        self.rows: list[tuple[str, float, float]] = []
        self._stack: list[list[Any]] = []

    def __enter__(self) -> CompileProfile:
        from numba.core import event

        profile = self

        class _Listener(event.Listener):
            def on_start(self, ev: Any) -> None:
                fn = ev.data["dispatcher"].py_func
                name = f"{fn.__module__.rsplit('.', 1)[-1]}.{fn.__qualname__}"
                profile._stack.append([name, time.process_time(), 0.0])

            def on_end(self, ev: Any) -> None:
                name, start, inner = profile._stack.pop()
                took = time.process_time() - start
                if profile._stack:
                    profile._stack[-1][2] += took
                profile.rows.append((name, took, took - inner))

        self._listener = _Listener()
        event.register("numba:compile", self._listener)
        return self

    def __exit__(self, *exc: object) -> None:
        from numba.core import event

        event.unregister("numba:compile", self._listener)

    def top(self, n: int) -> list[tuple[str, float, float]]:
        """The ``n`` compiles of most exclusive CPU, summed per kernel name."""
        total: dict[str, list[float]] = {}
        for name, inclusive, exclusive in self.rows:
            acc = total.setdefault(name, [0.0, 0.0])
            acc[0] += inclusive
            acc[1] += exclusive
        ranked = sorted(total.items(), key=lambda kv: -kv[1][1])[:n]
        return [(name, inc, exc) for name, (inc, exc) in ranked]


def compile_group(group: str, profile: int = 0) -> tuple[str, float, float, list]:
    """Compile / load the kernels of ``group``; (group, wall s, CPU s of this process, the
    ``profile`` most expensive compiles as (kernel, inclusive CPU s, exclusive CPU s))."""
    if profile:
        with CompileProfile() as prof:
            result = compile_group(group)
        return (*result[:3], prof.top(profile))
    import numpy as np

    from autotight_ros.estimators import warmup
    from autotight_ros.estimators.config import EstimatorConfig

    wall, cpu = time.perf_counter(), time.process_time()
    if group == "wahba":
        from autotight_ros.estimators.wahba import WahbaEstimator
        from autotight_ros.problems.wahba import simulate_stereo

        estimator, rng = WahbaEstimator(EstimatorConfig()), np.random.default_rng(0)
        for (
            n
        ) in warmup.WARMUP_LANDMARKS:  # the sizes the node's warm-up runs (estimators/warmup.py)
            gt, meas = simulate_stereo(rng, noise=1.0, n_landmarks=n)
            estimator.estimate(meas)  # the fused path (init=None)
            estimator.estimate(meas, init=gt)  # the general path (an initial pose)
    elif group == "front":  # the stereo triangulation shares no callee with the Wahba paths
        warmup.warm_up_stereo_front()
    elif group == "range":
        from autotight_ros.estimators.range_only import RangeOnlyEstimator
        from autotight_ros.problems.range_only import RangeOnlyLifter

        _, meas = RangeOnlyLifter(n_positions=1, lifting="z", d=3).simulate(
            np.random.default_rng(0), noise=0.05, n_anchors=8
        )
        RangeOnlyEstimator(EstimatorConfig(constraints="primary")).estimate(meas[0])
        warmup.warm_up_range(RangeOnlyEstimator(EstimatorConfig()))
        from autotight_ros.estimators.range_robust import warm_up as warm_up_robust

        warm_up_robust()  # the consensus subset fits (kernels/range_consensus.py)
    elif group == "sdp":
        from autotight_ros.kernels.sdp_ipm import warm_up as warm_up_sdp
        from autotight_ros.kernels.sdp_post import warm_up as warm_up_sdp_post

        warm_up_sdp()
        warm_up_sdp_post()  # the fused per-pose call of sdp.fast
    else:
        raise ValueError(f"unknown kernel group {group!r}; one of {sorted(_all_groups())}")
    _mark_ready(group)
    return group, time.perf_counter() - wall, time.process_time() - cpu, []


def ready_marker(group: str) -> Path:
    """File that says the kernels of ``group`` were compiled into the kernel cache by these
    sources (the key: ``paths.source_hash``, every .py file of the package)."""
    from autotight_ros.kernels.backend import kernel_cache_dir
    from autotight_ros.paths import source_hash

    return Path(kernel_cache_dir()) / f"ready-{group}-{source_hash()}"


def _mark_ready(group: str) -> None:
    try:
        marker = ready_marker(group)
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.touch()
    except OSError:  # a read-only cache: the next process checks (loads) again
        pass


def groups_of(nodes: Sequence[str]) -> list[str]:
    """The kernel groups of ``nodes`` in compile order (``ORDER``)."""
    return [g for g in ORDER if any(g in GROUPS[node] for node in nodes)]


def missing_groups(nodes: Sequence[str]) -> list[str]:
    """The groups of ``nodes`` without a ready marker (``ready_marker``), in compile order."""
    return [g for g in groups_of(nodes) if not ready_marker(g).exists()]


class Background:
    """Compile ``groups`` in ``jobs`` spawned processes while the caller does other work (the
    demo simulates its recording meanwhile); :meth:`wait` blocks until the named groups are
    in the cache. Errors of a group are raised by :meth:`wait`."""

    def __init__(self, groups: Sequence[str], jobs: int = 0, opt: str | None = None) -> None:
        set_opt_level(opt or os.environ.get("NUMBA_OPT", str(DEFAULT_OPT)))
        jobs = max(1, min(jobs or (os.cpu_count() or 1), len(groups)))
        self._pool = ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"))
        self.started = time.perf_counter()
        self.futures = {g: self._pool.submit(compile_group, g) for g in groups}

    def wait(self, groups: Sequence[str]) -> list[tuple[str, float, float, list]]:
        """Results ``(group, wall s, CPU s, [])`` of those of ``groups`` started here."""
        return [self.futures[g].result() for g in groups if g in self.futures]

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def _all_groups() -> set[str]:
    return {g for groups in GROUPS.values() for g in groups}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m autotight_ros.estimators.precompile", description=__doc__.split("\n\n")[0]
    )
    p.add_argument(
        "--nodes",
        nargs="+",
        choices=sorted(GROUPS),
        default=sorted(GROUPS),
        help="compile the kernels of these nodes (default: all)",
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=0,
        help="parallel processes (default: CPU count, at most one per group)",
    )
    p.add_argument(
        "--opt",
        default=os.environ.get("NUMBA_OPT", str(DEFAULT_OPT)),
        help="LLVM optimisation level of the compiled kernels (NUMBA_OPT; default: "
        f"{DEFAULT_OPT}, or the environment's NUMBA_OPT). 0 is refused: numba cannot cache "
        "those kernels",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="compile (load) every group, also those with a ready marker of these sources",
    )
    p.add_argument(
        "--profile",
        type=int,
        default=0,
        metavar="N",
        help="print the N kernels of each group whose compile took the most CPU (exclusive of "
        "their callees); on a filled cache nothing compiles",
    )
    args = p.parse_args(argv)
    if args.opt not in OPT_LEVELS:
        p.error(f"--opt / NUMBA_OPT must be one of {', '.join(OPT_LEVELS)}, got {args.opt!r}")
    set_opt_level(args.opt)
    from autotight_ros.kernels.backend import kernel_cache_dir

    groups = groups_of(args.nodes) if args.force or args.profile else missing_groups(args.nodes)
    if not groups:
        print(f"kernels of {' + '.join(args.nodes)} already in {kernel_cache_dir()} (--force)")
        return 0
    jobs = max(1, min(args.jobs or (os.cpu_count() or 1), len(groups)))
    started = time.perf_counter()
    task = partial(compile_group, profile=max(0, args.profile))
    if jobs == 1:
        results = [task(g) for g in groups]
    else:  # spawn: fresh interpreters (no forked numba / BLAS state)
        with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) as pool:
            results = list(pool.map(task, groups))
    wall = time.perf_counter() - started
    for g, _, c, top in results:
        if top:
            print(f"{g} ({c:.1f} s CPU): kernel, compile CPU s inclusive / exclusive of callees")
            for name, inclusive, exclusive in top:
                print(f"  {name:<48} {inclusive:7.2f} {exclusive:7.2f}")
    parts = ", ".join(f"{g} {w:.1f} s ({c:.1f} s CPU)" for g, w, c, _ in results)
    print(
        f"kernels of {' + '.join(args.nodes)} ready in {kernel_cache_dir()}: {wall:.1f} s with "
        f"{jobs} process{'es' if jobs > 1 else ''} ({parts})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
