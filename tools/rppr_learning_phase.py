"""Learning phase of ``autotight-learn rppr|rplr`` (AutoTemplate groups and their tightness checks,
no eq-25 reduction), seed 0, and the learned set on given instances: the numbers of the robust
sections of docs/learning-robust.md.

    python tools/rppr_learning_phase.py                 # rPPR learning phase, seed 0
    python tools/rppr_learning_phase.py --fresh 0 1 2   # templates (no SDP) -> instances 0, 1, 2
    python tools/rppr_learning_phase.py --problem rplr --fresh 0
    python tools/rppr_learning_phase.py --fresh 0 --groups 7 --domain   # + pair group, |t| <= T
    python tools/rppr_learning_phase.py --problem rplr --fresh 0 --templates DIR/rppr.json

``--groups 7`` adds the pair group {h, theta, w_0, w_1, z_0, z_1} (the "..." of table II) to the
six of table III, which completes the set (every quadratic relation of the lifting); ``--domain``
adds the primary inequality |t| <= T of [7] to the SDP.
"""

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from autotight_ros.constraints.apply import apply_templates  # noqa: E402
from autotight_ros.learning.autotemplate import (  # noqa: E402
    VariableGroup,
    learn_group,
    learn_templates,
    primary_templates,
)
from autotight_ros.learning.specs import ROBUST_PAIR_GROUP, make_spec  # noqa: E402
from autotight_ros.learning.tightness import check_tightness, make_setup  # noqa: E402
from autotight_ros.problems.registration_tls import RegistrationTLSLifter  # noqa: E402


def robust_templates(groups, rng) -> list:
    """Templates of ``groups`` learned on a two-match lifter (no SDP solves)."""
    small = RegistrationTLSLifter(n_points=2)
    known, templates = primary_templates(small), []
    for gi, g in enumerate(groups):
        now = [t for t in known if set(t.variables) <= set(g.variables)]
        known = [t for t in known if t not in now]
        templates += now
        templates += learn_group(small, g, templates, rng, gi).templates
    return templates


def fresh(problem: str, seeds, n_groups: int, domain: bool, templates_file=None) -> None:
    """All groups learned (no tightness checks), or the templates of ``templates_file`` (e.g. the
    rppr.json of ``autotight-learn rppr``: rPPR and rPLR share the lifting), applied to the
    example size, checked on seeds."""
    spec = make_spec(problem)
    groups = list(spec.groups) + ([VariableGroup(ROBUST_PAIR_GROUP)] if n_groups == 7 else [])
    t0 = time.perf_counter()
    if templates_file:
        from autotight_ros.constraints.templates import load_templates

        templates = load_templates(templates_file).templates
    else:
        templates = robust_templates(groups, np.random.default_rng(0))
    mats, _ = apply_templates(templates, spec.lifter.var_dims)
    print(
        f"{problem} N={spec.lifter.n_points}: {len(templates)} templates, {len(mats) + 1} "
        f"constraints incl. A0 ({time.perf_counter() - t0:.1f} s)",
        flush=True,
    )
    ineq = spec.lifter.get_B_domain() if domain else None
    for seed in seeds:
        rng = np.random.default_rng(seed)
        setup = make_setup(
            spec.lifter,
            spec.simulate,
            spec.local_solve,
            rng,
            settings=spec.sdp_settings,
            inequalities=ineq,
        )
        t0 = time.perf_counter()
        r = check_tightness(setup, mats)
        print(
            f"seed {seed}: cost_tight {r.cost_tight} rank_tight {r.rank_tight} RDG {r.rdg:.3g} "
            f"SVR {r.svr:.3g} status {r.status} {time.perf_counter() - t0:.0f} s",
            flush=True,
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--problem", choices=("rppr", "rplr"), default="rppr")
    ap.add_argument("--fresh", type=int, nargs="+", help="seeds of instances to check")
    ap.add_argument("--groups", type=int, choices=(6, 7), default=6)
    ap.add_argument("--domain", action="store_true", help="impose |t| <= T (inequality)")
    ap.add_argument("--templates", help="template file to apply instead of learning (--fresh)")
    args = ap.parse_args()
    if args.fresh:
        fresh(args.problem, args.fresh, args.groups, args.domain, args.templates)
        return
    spec = make_spec(args.problem)
    rng = np.random.default_rng(0)  # as run_learning(spec, seed=0)
    setup = make_setup(
        spec.lifter, spec.simulate, spec.local_solve, rng, settings=spec.sdp_settings
    )
    t0 = time.perf_counter()
    learning = learn_templates(setup, spec.groups, rng, target=spec.target, progress=print)
    print(
        f"found {learning.n_found} (incl. A0), groups used {learning.groups_used}, "
        f"{len(learning.templates)} templates, {time.perf_counter() - t0:.1f} s"
    )
    for check in learning.checks:
        print(None if check is None else check.to_dict())


if __name__ == "__main__":
    main()
