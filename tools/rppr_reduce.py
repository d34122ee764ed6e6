"""Sufficient subset (paper 000 V-D, eq 25 + bisection) of the robust registration problems' learned
set on the example of ``autotight-learn rppr|rplr --seed S``, with the time of every solve.

    python tools/rppr_reduce.py --problem rplr --seed 1 --resolution 100 \
        --out tools/results/rppr_learning/rplr_reduce.json
    python tools/rppr_reduce.py --problem rppr --seed 0 --out DIR/rppr_reduce.json

The templates are the six groups of table III learned on a two-match lifter without SDP solves
(``rppr_learning_phase.robust_templates``: the same templates as ``autotight-learn``'s, since rPPR
and rPLR share the lifting), applied to the example size; the instance is the one
``autotight-learn --seed S`` draws (``make_setup`` with ``default_rng(S)``). ``--resolution R``
stops the bisection at an interval of R constraints (the reported k is tight, and at most R - 1
above the smallest tight prefix of the eq-25 order). The JSON is rewritten after every solve.
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rppr_learning_phase import robust_templates  # noqa: E402

from autotight_ros.constraints.apply import apply_templates  # noqa: E402
from autotight_ros.learning.reduce import reduce_constraints  # noqa: E402
from autotight_ros.learning.specs import make_spec  # noqa: E402
from autotight_ros.learning.tightness import make_setup  # noqa: E402


def run(problem: str, seed: int, resolution: int, out: Path, templates_file=None) -> dict:
    spec = make_spec(problem)
    t0 = time.perf_counter()
    if templates_file:
        from autotight_ros.constraints.templates import load_templates

        templates = load_templates(templates_file).templates
    else:
        templates = robust_templates(spec.groups, np.random.default_rng(0))
    mats, sources = apply_templates(templates, spec.lifter.var_dims)
    t_templates = time.perf_counter() - t0
    setup = make_setup(
        spec.lifter,
        spec.simulate,
        spec.local_solve,
        np.random.default_rng(seed),
        settings=spec.sdp_settings,
    )
    doc: dict = {
        "command": " ".join(["tools/rppr_reduce.py"] + sys.argv[1:]),
        "problem": problem,
        "seed": seed,
        "resolution": resolution,
        "n_templates": len(templates),
        "n_found_incl_A0": len(mats) + 1,
        "t_templates_s": t_templates,
        "q_hat": setup.cost_local,
        "log": [],
        "partial": True,
    }

    def say(msg: str) -> None:
        print(msg, flush=True)
        doc["log"].append(msg)
        _write(out, doc)

    say(f"{problem} seed {seed}: {len(mats) + 1} constraints incl. A0 ({t_templates:.1f} s)")
    red = reduce_constraints(setup, mats, resolution=resolution, progress=say)
    k = red.k_cost
    full, suff = red.evaluations.get(len(mats)), red.evaluations.get(k) if k is not None else None
    used = None if k is None else sorted({int(sources[i]) for i in red.order[:k]})
    doc.update(
        {
            "partial": False,
            "l1_status": red.l1_status,
            "k_cost": k,
            # largest prefix below k_cost found not cost-tight (k_cost - k_lo <= resolution)
            "k_lo": None
            if k is None
            else max(
                (kk for kk, r in red.evaluations.items() if kk < k and not r.cost_tight),
                default=None,
            ),
            "k_rank": red.k_rank,
            "n_sufficient_incl_A0": None if k is None else k + 1,
            "n_templates_sufficient": None if used is None else len(used),
            "full": None if full is None else full.to_dict(),
            "sufficient": None if suff is None else suff.to_dict(),
            "evaluations": {str(kk): r.to_dict() for kk, r in sorted(red.evaluations.items())},
            "timings": {
                "l1_s": red.timings["l1_s"],
                "sdp_s": {str(kk): v for kk, v in sorted(red.timings["sdp_s"].items())},
                "reduction_s": red.seconds,
            },
        }
    )
    _write(out, doc)
    return doc


def _write(out: Path, doc: dict) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=1, default=float))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--problem", choices=("rppr", "rplr"), default="rplr")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--resolution", type=int, default=1, help="bisection stops at this interval")
    ap.add_argument("--templates", help="template file instead of learning the six groups")
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    doc = run(a.problem, a.seed, a.resolution, a.out, a.templates)
    print(
        f"found {doc['n_found_incl_A0']}, sufficient {doc['n_sufficient_incl_A0']} "
        f"(l1 {doc['l1_status']}, {doc['timings']['reduction_s']:.0f} s)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
