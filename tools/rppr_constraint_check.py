"""Are the applied rPLR constraints valid at the example's local solution and on random feasible
points? max |x^T A_i x| / |A_i|_F over the 2294 constraints of the six groups (seed-1 instance
of ``autotight-learn rplr``), and the rotation's orthonormality at x_hat.

    python tools/rppr_constraint_check.py
"""

import os
import sys
from pathlib import Path

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
from rppr_learning_phase import robust_templates  # noqa: E402

from autotight_ros.constraints.apply import apply_templates  # noqa: E402
from autotight_ros.learning.specs import make_spec  # noqa: E402
from autotight_ros.learning.tightness import make_setup  # noqa: E402


def main() -> None:
    spec = make_spec("rplr")
    t = robust_templates(spec.groups, np.random.default_rng(0))
    mats, _ = apply_templates(t, spec.lifter.var_dims)
    setup = make_setup(
        spec.lifter,
        spec.simulate,
        spec.local_solve,
        np.random.default_rng(1),
        settings=spec.sdp_settings,
    )
    x = setup.x_hat / setup.x_hat[spec.lifter.h_index]
    res = np.array([abs(x @ (A @ x)) / sp.linalg.norm(A) for A in mats])
    print(f"x_hat: max {res.max():.3g}, n > 1e-6: {(res > 1e-6).sum()}, |x_hat|^2 {x @ x:.4g}")
    rng = np.random.default_rng(5)
    worst = np.zeros(len(mats))
    for _ in range(20):
        xs = spec.lifter.lift(spec.lifter.sample_theta(rng))
        worst = np.maximum(worst, [abs(xs @ (A @ xs)) / sp.linalg.norm(A) for A in mats])
    print(f"20 samples: max {worst.max():.3g}, n > 1e-6: {(worst > 1e-6).sum()}")
    C = x[4:13].reshape(3, 3, order="F")
    print(f"|C^T C - I|_max {np.abs(C.T @ C - np.eye(3)).max():.3g}, det {np.linalg.det(C):.6f}")
    print(f"theta_hat {np.round(spec.lifter.theta_from_x(x), 4)}, q_hat {setup.cost_local:.8g}")


if __name__ == "__main__":
    main()
