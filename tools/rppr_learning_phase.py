"""Learning phase of ``autotight-learn rppr`` (AutoTemplate groups and their tightness checks,
no eq-25 reduction), seed 0: the numbers of the rPPR section of docs/learning.md.

    python tools/rppr_learning_phase.py
"""

import time

import numpy as np

from autotight_ros.learning.autotemplate import learn_templates
from autotight_ros.learning.specs import make_spec
from autotight_ros.learning.tightness import make_setup


def main() -> None:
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
