"""Benchmark suite: ``python -m benchmarks.run --out DIR [--quick]``.

Writes ``DIR/latest.json`` (keys ``wahba_latency_ms``, ``wahba_scaling_ms``, ``ro_latency_ms``,
``ro_robust_latency_ms``, ``learning_s``, ``node_throughput_hz``, ``node_latency_ms``, ``node_overload``, ``detector_latency_ms``,
``cold_start``, ``machine``) and ``DIR/latest.md``. A peer that cannot run here is recorded as
``{"missing": reason}``. Exit status 1 when the suite itself broke (a case raised, an available
solver failed on every instance, an error is not finite, or one of our own entries -- ``ours_*``,
learning, node benchmark -- is missing), else 0.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import traceback
import warnings
from collections.abc import Callable
from pathlib import Path

from . import machine, range_robust
from .cases import is_missing, missing
from .cold_start import cold_start
from .config import SuiteConfig
from .detector_cases import detector_latency
from .learning_cases import learning_seconds
from .report import markdown
from .solver_cases import range_latency, wahba_latency, wahba_scaling

RESULT_KEYS = (
    "wahba_latency_ms",
    "wahba_scaling_ms",
    "ro_latency_ms",
    "ro_robust_latency_ms",
    "learning_s",
    "node_throughput_hz",
    "node_latency_ms",
    "node_overload",
    "detector_latency_ms",
    "cold_start",
    "machine",
)


def _node_case(cfg: SuiteConfig, log) -> dict:
    from .node_cases import node_benchmark  # rclpy only here; an ImportError is a crashed case

    return node_benchmark(cfg, log)


def _overload_case(cfg: SuiteConfig, log) -> dict:
    from .overload import overload_benchmark  # rclpy + a publisher process

    return overload_benchmark(cfg, log)


def _guard(name: str, fn: Callable[[], object], problems: list[str], log) -> object:
    """Run one case; a crash becomes a recorded problem instead of killing the other cases."""
    try:
        return fn()
    except Exception as exc:  # noqa: BLE001 - a crashing case is recorded, the others still run
        log(traceback.format_exc())
        problems.append(f"{name}: {type(exc).__name__}: {exc}")
        return missing(f"benchmark case crashed: {type(exc).__name__}: {exc}")


def _solver_entries(results: dict):
    """Yield (path, entry) for every per-solver entry in the solver cases."""
    for name, e in results.get("wahba_latency_ms", {}).items():
        yield f"wahba_latency_ms.{name}", e
    for n, per in results.get("wahba_scaling_ms", {}).items():
        for name, e in per.items() if isinstance(per, dict) and not is_missing(per) else []:
            yield f"wahba_scaling_ms.{n}.{name}", e
    for name, e in results.get("ro_latency_ms", {}).items():
        yield f"ro_latency_ms.{name}", e
        for n, c in e.get("by_anchors", {}).items() if not is_missing(e) else []:
            yield f"ro_latency_ms.{name}.by_anchors.{n}", c


#: results of our own code: any of them missing means the suite is broken
OWN_SECTIONS = (
    "learning_s",
    "node_throughput_hz",
    "node_latency_ms",
    "node_overload",
    "detector_latency_ms",
)


def broken_entries(results: dict) -> list[str]:
    """Entries that mean the suite or a solver is broken (a peer that cannot run here is not)."""
    bad = [
        f"{key}: {results[key]['missing']}"
        for key in OWN_SECTIONS
        if key in results and is_missing(results[key])
    ]
    for path, e in _solver_entries(results):
        if is_missing(e):
            own = path.split(".")[-1].startswith("ours_") or ".ours_" in path
            if own or e["missing"].startswith("failed on every instance"):
                bad.append(f"{path}: {e['missing']}")
        elif not all(math.isfinite(e[k]) for k in ("p50", "p95", "err_pos_m")):
            bad.append(f"{path}: non-finite number in {e}")
    return bad


def _json_safe(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    return obj


def run_suite(
    cfg: SuiteConfig, out_dir: Path, log: Callable[[str], None] = print
) -> tuple[dict, list[str]]:
    """Run every case, write latest.json and latest.md, return (results, problems)."""
    warnings.filterwarnings(
        "ignore", message="Solution may be inaccurate"
    )  # cvxpy; statuses are checked
    started = time.perf_counter()
    problems: list[str] = []
    results: dict = {}
    results["wahba_latency_ms"] = _guard(
        "wahba_latency", lambda: wahba_latency(cfg, log), problems, log
    )
    results["wahba_scaling_ms"] = _guard(
        "wahba_scaling", lambda: wahba_scaling(cfg, log), problems, log
    )
    results["ro_latency_ms"] = _guard(
        "range_latency", lambda: range_latency(cfg, log), problems, log
    )
    results["ro_robust_latency_ms"] = _guard(
        "range_robust_latency", lambda: range_robust.suite_case(cfg, log), problems, log
    )
    results["learning_s"] = _guard("learning", lambda: learning_seconds(log=log), problems, log)
    node = _guard("node", lambda: _node_case(cfg, log), problems, log)
    if is_missing(node):
        node = {"node_throughput_hz": node, "node_latency_ms": node}
    results.update(node)
    results["node_overload"] = _guard(
        "node_overload", lambda: _overload_case(cfg, log), problems, log
    )
    results["detector_latency_ms"] = _guard(
        "detector", lambda: detector_latency(cfg, log), problems, log
    )
    results["cold_start"] = _guard("cold_start", lambda: cold_start(False, log), problems, log)
    settings = cfg.settings()
    settings["wall_s"] = round(time.perf_counter() - started, 1)
    results["machine"] = machine.describe(settings)
    results = {k: results[k] for k in RESULT_KEYS}
    problems += broken_entries(results)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "latest.json").write_text(
        json.dumps(_json_safe(results), indent=2, allow_nan=False) + "\n"
    )
    (out_dir / "latest.md").write_text(markdown(results))
    log(f"wrote {out_dir / 'latest.json'} and latest.md in {settings['wall_s']} s")
    return results, problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.run", description=__doc__.split("\n")[0]
    )
    parser.add_argument(
        "--out", type=Path, required=True, help="output directory for latest.json/.md"
    )
    parser.add_argument("--quick", action="store_true", help="CI mode: small budgets, < 2 minutes")
    args = parser.parse_args(argv)
    cfg = SuiteConfig.quick() if args.quick else SuiteConfig()
    _, problems = run_suite(cfg, args.out)
    for p in problems:
        print(f"BROKEN: {p}", file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
