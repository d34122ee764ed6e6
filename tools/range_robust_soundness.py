"""Soundness of the robust range-only fix on robust families, by an oracle sharing no code.

    python tools/range_robust_soundness.py --n 300 --out tools/results/range_robust_soundness.json

Families: 5..8 anchors, outlier fraction 0..40 %, NLOS-like outliers (+0.3..2.5 m, always longer).
For every fix the package trusts (``RobustRangeLocalizer``, robust = consensus) the oracle
re-solves the certificate's own claim from scratch: the weighted eq-26 cost
``sum_k w_k (d_k^2 - |m_k - x|^2)^2``, ``w_k = 1 / (4 s_k^2 (d_k^2 + s_k^2))``, over the inlier
ranges, minimised by a brute-force grid (0.1 m over the anchors' box +- 3 m) and Nelder-Mead from
its 8 best cells (numpy / scipy only, nothing of the package). A *false certificate* is a trusted
fix whose cost the oracle beats by more than 1e-6 (1 + cost) at a point farther than the published
radius (and 1 cm) away. Also reported: trusted fixes farther than 1 m from the truth, and trusted
fixes that kept an NLOS range among their inliers.

Half the instances take the node's uncalibrated route: every range also carries one common
offset (0..0.25 m, an uncalibrated antenna delay) and the gate of the range node without a
calibration file is on (``max_error_m = 1``, ``uncalibrated``; family name ``uncal``).
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def oracle_min(A, r, s):
    w = 1.0 / (4.0 * s * s * (r * r + s * s))
    lo, hi = A.min(0) - 3.0, A.max(0) + 3.0
    axes = [np.arange(lo[i], hi[i] + 1e-9, 0.1) for i in range(3)]
    G = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    c = np.zeros(len(G))
    for k in range(len(r)):
        c += w[k] * (r[k] ** 2 - ((G - A[k]) ** 2).sum(1)) ** 2

    def f(p):
        return float(np.sum(w * (r * r - ((A - p) ** 2).sum(1)) ** 2))

    best = (np.inf, None)
    for i in np.argsort(c)[:8]:
        o = minimize(
            f, G[i], method="Nelder-Mead", options={"xatol": 1e-7, "fatol": 1e-12, "maxiter": 4000}
        )
        if o.fun < best[0]:
            best = (float(o.fun), o.x)
    return best, f


def run(n: int, seed: int, node_gates: bool = False) -> dict:
    from autotight_ros.estimators import EstimatorConfig, RangeLocalizer
    from autotight_ros.estimators.range_robust import RobustRangeConfig, RobustRangeLocalizer
    from autotight_ros.types import PointMap

    rng = np.random.default_rng(seed)
    rows = {
        "instances": 0,
        "trusted": 0,
        "false_certificates": 0,
        "trusted_over_1m": 0,
        "trusted_with_nlos_inlier": 0,
        "by_family": {},
        "wrong_cases": [],
    }
    for i in range(n):
        na = int(rng.integers(5, 9))
        frac = float(rng.choice([0.0, 0.2, 0.4]))
        A = np.column_stack(
            [rng.uniform(-4, 4, na), rng.uniform(-4, 4, na), rng.uniform(0.3, 3, na)]
        )
        x = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(0.5, 2.0)])
        s = np.full(na, float(rng.choice([0.03, 0.1])))
        r = np.linalg.norm(A - x, axis=1) + s * rng.normal(size=na)
        k = int(np.floor(frac * na))
        bad = rng.choice(na, k, replace=False)
        r[bad] += rng.uniform(0.3, 2.5, k)
        uncal = bool(rng.integers(0, 2))
        if uncal:
            r += rng.uniform(0.0, 0.25)
        ids = np.arange(na)
        loc = RobustRangeLocalizer(
            RangeLocalizer(PointMap(ids=ids, points=A), EstimatorConfig()),
            RobustRangeConfig(
                max_error_m=1.0 if (uncal or node_gates) else 0.0,
                uncalibrated=uncal,
                influence_gate=node_gates and not uncal,  # the node's auto: on with a file
            ),
        )
        e = loc.localize(ids, r, sigmas=s)
        fam = f"N={na} out={int(100 * frac)}%" + (" uncal" if uncal else "")
        fr = rows["by_family"].setdefault(fam, {"instances": 0, "trusted": 0, "false": 0})
        rows["instances"] += 1
        fr["instances"] += 1
        if not e.trusted:
            continue
        rows["trusted"] += 1
        fr["trusted"] += 1
        inl = np.array([j for j in ids if j not in set(e.outlier_ids)])
        (c_or, p_or), f = oracle_min(A[inl], r[inl], s[inl])
        c_fix = f(np.asarray(e.position, float))
        far = np.linalg.norm(p_or - e.position) > max(float(e.radius_pos_m), 0.01)
        if c_or < c_fix - 1e-6 * (1 + c_fix) and far:
            rows["false_certificates"] += 1
            fr["false"] += 1
        err = float(np.linalg.norm(e.position - x))
        kept_bad = sorted(set(bad.tolist()) & set(inl.tolist()))
        rows["trusted_over_1m"] += int(err > 1.0)
        rows["trusted_with_nlos_inlier"] += int(bool(kept_bad))
        if err > 1.0 or kept_bad:
            rows["wrong_cases"].append(
                {
                    "family": fam,
                    "error_m": err,
                    "nlos": sorted(bad.tolist()),
                    "rejected": list(e.outlier_ids),
                    "robust": e.robust,
                    "chi2": float(e.chi2),
                    "chi2_bound": float(e.chi2_bound),
                    "nlos_kept": kept_bad,
                    "nlos_bias_m": [
                        float(v) for v in (r - np.linalg.norm(A - x, axis=1))[kept_bad]
                    ],
                }
            )
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=300)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument(
        "--node-gates",
        action="store_true",
        help="calibrated families with the node's max_error_m 1 and influence_gate (auto)",
    )
    a = p.parse_args(argv)
    res = run(a.n, a.seed, a.node_gates)
    res["command"] = "tools/range_robust_soundness.py " + " ".join(argv or sys.argv[1:])
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(res, indent=1))
    print(json.dumps({k: v for k, v in res.items() if k not in ("by_family",)}, indent=1))
    return 0 if res["false_certificates"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
