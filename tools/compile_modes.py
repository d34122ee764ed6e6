#!/usr/bin/env python3
"""Compile CPU of one kernel group under an LLVM setting, and the per-pose CPU of the Wahba
kernels it leaves in the cache (docs/robot.md, "First run", the settings measured and not
shipped).

``python tools/compile_modes.py compile GROUP MODE`` compiles ``GROUP`` (``precompile.GROUPS``)
into a fresh cache ``/tmp/kc_modes_<GROUP>_<MODE>_<pid>`` and prints its CPU seconds;
``python tools/compile_modes.py time CACHE`` prints the Wahba fused / general path's ms CPU per
pose (minimum of 7 repeats over 30 poses) with the kernels of ``CACHE`` (run it for two caches,
interleaved). Modes (this process only: it compiles nothing else):

- ``base``: ``NUMBA_OPT=1``, as ``precompile`` ships;
- ``novec``: also ``NUMBA_LOOP_VECTORIZE=0`` (numba 0.68 runs no SLP vectoriser anyway);
- ``lib0``: numba's own library functions (``np.dot``, ``np.linalg`` glue, ...) compiled at
  level 0 when a kernel calls them (they are linked into that kernel and optimised again there);
- ``tm0``: machine code at LLVM CodeGenOpt level 0 (the target machine), IR passes at 1.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
MODES = ("base", "novec", "lib0", "tm0")


def _lib0() -> None:
    """numba's library functions at level 0 when compiled inside another compile."""
    from numba.core import config, event

    level = type(config.OPT)
    stack: list[Any] = []

    class _Levels(event.Listener):
        def on_start(self, ev: Any) -> None:
            own = ev.data["dispatcher"].py_func.__module__.startswith("autotight_ros")
            stack.append(config.OPT)
            if len(stack) > 1 and not own:
                config.OPT = level(0)

        def on_end(self, ev: Any) -> None:
            config.OPT = stack.pop()

    event.register("numba:compile", _Levels())


def _tm0() -> None:
    """Create numba's code generator (its target machine) at level 0, then passes at 1."""
    from numba.core import config, registry

    level = type(config.OPT)
    config.OPT = level(0)
    registry.cpu_target.target_context.codegen()
    config.OPT = level(1)


def compile_mode(group: str, mode: str) -> str:
    """Compile ``group`` under ``mode`` in a fresh cache; one result line."""
    cache = f"/tmp/kc_modes_{group}_{mode}_{os.getpid()}"
    os.environ["AUTOTIGHT_KERNEL_CACHE"] = cache
    os.environ["NUMBA_OPT"] = "1"
    if mode == "novec":
        os.environ["NUMBA_LOOP_VECTORIZE"] = "0"
    started = time.process_time()
    if mode == "lib0":
        _lib0()
    elif mode == "tm0":
        _tm0()
    from autotight_ros.estimators.precompile import compile_group

    _, wall, cpu, _ = compile_group(group)
    total = time.process_time() - started
    return (
        f"{group} {mode}: {cpu:.1f} s CPU ({total:.1f} s with imports, {wall:.1f} s wall) {cache}"
    )


def time_cache(cache: str) -> str:
    """ms CPU per pose of the Wahba fused and general path with the kernels of ``cache``."""
    os.environ["AUTOTIGHT_KERNEL_CACHE"] = cache
    import numpy as np

    from autotight_ros.estimators.config import EstimatorConfig
    from autotight_ros.estimators.wahba import WahbaEstimator
    from autotight_ros.problems.wahba import simulate_stereo

    rng = np.random.default_rng(1)
    est = WahbaEstimator(EstimatorConfig())
    poses = [simulate_stereo(rng, noise=1.0, n_landmarks=n) for n in (8, 12, 20) * 10]
    for gt, meas in poses[:3]:  # load the kernels before the clock starts
        est.estimate(meas)
        est.estimate(meas, init=gt)

    def cpu_ms(fn) -> float:
        runs = []
        for _ in range(7):
            started = time.process_time()
            for item in poses:
                fn(item)
            runs.append(1e3 * (time.process_time() - started) / len(poses))
        return min(runs)

    fused = cpu_ms(lambda p: est.estimate(p[1]))
    general = cpu_ms(lambda p: est.estimate(p[1], init=p[0]))
    return f"{cache}: fused {fused:.3f} ms, general {general:.3f} ms CPU per pose"


def main(argv: list[str]) -> int:
    if len(argv) == 3 and argv[0] == "compile" and argv[2] in MODES:
        print(compile_mode(argv[1], argv[2]))
        return 0
    if len(argv) == 2 and argv[0] == "time":
        print(time_cache(argv[1]))
        return 0
    print(__doc__.split("\n\n")[1], file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
