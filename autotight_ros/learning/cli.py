"""``autotight-learn``: learn, reduce and ship constraint templates (paper 000 IV-V).

    autotight-learn PROBLEM [--lifting z|y] [--n-positions N] [--n-landmarks N] [--seed S] --out DIR

PROBLEM is ``wahba`` (point-point registration), ``point-line`` (weights I - v v^T),
``range-only`` (lifting z or y), ``range-tls``, the robust ``rppr`` / ``rplr`` (TLS, paper 000
VI-D), or the AutoTight study ``stereo-2d`` (lifting u or ut; reported,
no templates file). Writes ``DIR/<name>.json`` (templates, see
:mod:`autotight_ros.constraints.templates`), ``DIR/<name>.report.json`` (counts, tightness,
timings t_n/t_a/t_s/t_r as in table III) and ``DIR/<name>.tightness.png`` (fig. 6/14) and
``DIR/<name>.spectrum.png`` (fig. 3). Also runs as ``python -m autotight_ros.learning.cli``.
"""

from __future__ import annotations

import os

# The problems here are tiny: multi-threaded BLAS only adds contention (measured 100x slower QR on
# a loaded 2-core machine). Set before numpy is imported; an explicit user setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="autotight-learn", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "problem",
        choices=("wahba", "range-only", "point-line", "stereo-2d", "range-tls", "rppr", "rplr"),
    )
    p.add_argument(
        "--lifting",
        choices=("z", "y", "u", "ut"),
        default=None,
        help="range-only substitution (eq 27 z, eq 28 y); stereo-2d: u or ut (u and u kron t)",
    )
    p.add_argument(
        "--n-positions",
        type=int,
        default=None,
        help="range-only positions of the example (default 3)",
    )
    p.add_argument(
        "--n-landmarks",
        type=int,
        default=None,
        help="landmarks/anchors of the example (default: wahba 3, point-line 5, range-only 10)",
    )
    p.add_argument(
        "--noise", type=float, default=None, help="noise std of the example (default: table II)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    allowed = {"range-only": ("z", "y"), "stereo-2d": ("u", "ut")}.get(args.problem, ())
    if args.lifting is not None and args.lifting not in allowed:
        print(
            f"autotight-learn: error: --lifting {args.lifting} is not valid for {args.problem} "
            f"(valid: {', '.join(allowed) or 'none'})",
            file=sys.stderr,
        )
        return 2
    for name in ("n_positions", "n_landmarks"):
        value = getattr(args, name)
        if value is not None and value < 1:
            print(
                f"autotight-learn: error: --{name.replace('_', '-')} must be >= 1", file=sys.stderr
            )
            return 2
    from tqdm import tqdm

    from autotight_ros.constraints.templates import save_templates
    from autotight_ros.learning.pipeline import run_learning
    from autotight_ros.learning.specs import make_spec

    try:
        spec = make_spec(args.problem, args.lifting, args.n_positions, args.n_landmarks, args.noise)
    except ValueError as exc:
        print(f"autotight-learn: error: {exc}", file=sys.stderr)
        return 2
    stages = len(spec.groups) + 4
    with tqdm(
        total=stages,
        desc=f"learning {spec.name}",
        disable=True if args.quiet else None,
        leave=False,
    ) as bar:

        def progress(msg: str) -> None:
            bar.set_postfix_str(msg[:60])
            bar.update(1)

        run = run_learning(spec, seed=args.seed, progress=progress)
        out: Path = args.out
        out.mkdir(parents=True, exist_ok=True)
        files = {}
        tpl_path = None
        if (
            spec.mode == "autotemplate"
        ):  # AutoTight studies learn setup-specific constraints: no file
            tpl_path = save_templates(run.template_set, out / f"{spec.name}.json")
            files["templates"] = tpl_path.name
        if not args.no_plots:
            from autotight_ros.learning.plots import plot_spectrum, plot_tightness_study

            files["spectrum_png"] = plot_spectrum(
                run.learning.groups,
                out / f"{spec.name}.spectrum.png",
                title=f"{spec.name}: data-matrix spectrum",
            ).name
            if run.study:
                files["tightness_png"] = plot_tightness_study(
                    run.study,
                    out / f"{spec.name}.tightness.png",
                    _thresholds(run),
                    run.reduction.k_cost,
                    run.reduction.k_rank,
                    title=f"{spec.name}: tightness study",
                ).name
        report = dict(run.report, files=files)
        (out / f"{spec.name}.report.json").write_text(
            json.dumps(report, indent=1, allow_nan=False) + "\n"
        )
        bar.update(bar.total - bar.n)
    r = run.report
    print(
        f"{spec.name}: {r['n_found']} found, {r['n_sufficient']} sufficient, cost_tight={r['cost_tight']}, "
        f"rank_tight={r['rank_tight']}, SVR={_fmt(r['svr'])}, RDG={_fmt(r['rdg'])}, "
        f"{r['seconds']:.3f} s" + (f" -> {tpl_path}" if tpl_path else "")
    )
    return 0


def _thresholds(run):
    from autotight_ros.sdp import TightnessThresholds

    return TightnessThresholds(**run.report["thresholds"])


def _fmt(v) -> str:
    return "n/a" if v is None else f"{v:.2e}"


if __name__ == "__main__":
    sys.exit(main())
