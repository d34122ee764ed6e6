"""Learning phase of ``autotight-learn rppr`` (AutoTemplate groups and their tightness checks,
no eq-25 reduction), seed 0: the numbers of the rPPR section of docs/learning.md.

    python tools/rppr_learning_phase.py            # learning phase, seed 0
    python tools/rppr_learning_phase.py --fresh 1 2  # templates (no SDP) -> new instances
"""

import argparse
import time

import numpy as np

from autotight_ros.constraints.apply import apply_templates
from autotight_ros.learning.autotemplate import learn_group, learn_templates, primary_templates
from autotight_ros.learning.specs import make_spec
from autotight_ros.learning.tightness import check_tightness, make_setup
from autotight_ros.problems.registration_tls import RegistrationTLSLifter


def fresh(seeds) -> None:
    """All six groups learned (no tightness checks), applied to new N = 4 instances."""
    spec = make_spec("rppr")
    rng = np.random.default_rng(0)
    small = RegistrationTLSLifter(n_points=2)
    known, templates = primary_templates(small), []
    for gi, g in enumerate(spec.groups):
        now = [t for t in known if set(t.variables) <= set(g.variables)]
        known = [t for t in known if t not in now]
        templates += now
        templates += learn_group(small, g, templates, rng, gi).templates
    mats, _ = apply_templates(templates, spec.lifter.var_dims)
    print("constraints", len(mats), flush=True)
    for seed in seeds:
        setup = make_setup(
            spec.lifter, spec.simulate, spec.local_solve, np.random.default_rng(seed)
        )
        t0 = time.perf_counter()
        r = check_tightness(setup, mats)
        print(seed, r.cost_tight, r.rank_tight, r.rdg, r.svr, r.status, time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fresh", type=int, nargs="+", help="seeds of new instances to check")
    args = ap.parse_args()
    if args.fresh:
        fresh(args.fresh)
        return
    spec = make_spec("rppr")
    rng = np.random.default_rng(0)  # as run_learning(spec, seed=0)
    setup = make_setup(spec.lifter, spec.simulate, spec.local_solve, rng)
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
