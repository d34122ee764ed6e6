#!/usr/bin/env python3
"""Independent check of the certified fixes with a declared tag height (estimators/range_height.py).

For random anchor sets (near-coplanar as STAR-loc s5, or spread in height), range noise, NLOS-like
positive biases on 0 / 20 / 40 % of the ranges and a declared height that is right, noisy or
wrong, every *certified* fix of ``RobustRangeLocalizer`` (tag height declared) is re-minimised by
an oracle that shares no code with the package: the weighted horizontal cost
``sum_k w_k (r_k^2 - |a_k - (p, z0)|^2)^2``, ``w_k = 1 / (4 (r_k^2 + s_k^2) s_k^2 + 4 dz_k^2
sh^2)``, written here from the model, on a 0.1 m grid over the anchors' box +- 10 m, then
scipy Nelder-Mead from the 5 best grid points. A false certificate: the oracle finds a cost
lower than the certified one by more than 1e-6 relative at a point farther than the certified
radius. Trusted fixes more than 1 m from the truth are listed (not false certificates: a wrong
declared height or an NLOS range inside the gates moves the optimum itself).

``python tools/range_height_soundness.py --n 300 --out tools/results/range_height_soundness.json``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.optimize import minimize


def oracle_cost(a, r, s, z0: float, sh: float):
    """The weighted horizontal cost as a function of p (2,) or of points (M, 2)."""
    a, r, s = (np.asarray(v, float) for v in (a, r, s))
    dz = z0 - a[:, 2]
    w = 1.0 / (4.0 * (r * r + s * s) * s * s + 4.0 * dz * dz * sh * sh)

    def f(p):
        p = np.asarray(p, float)
        P = p.reshape(-1, 2)
        d2 = (P[:, None, 0] - a[None, :, 0]) ** 2 + (P[:, None, 1] - a[None, :, 1]) ** 2
        e = r[None] ** 2 - d2 - dz[None] ** 2
        out = np.sum(w[None] * e * e, axis=1)
        return float(out[0]) if p.ndim == 1 else out

    return f


def oracle_min(f, lo, hi, step: float = 0.1) -> tuple[float, np.ndarray]:
    """(lowest cost, its point): grid of ``step`` over [lo, hi], Nelder-Mead from the 5 best."""
    xs = np.arange(lo[0], hi[0] + step, step)
    ys = np.arange(lo[1], hi[1] + step, step)
    G = np.array(np.meshgrid(xs, ys)).reshape(2, -1).T
    vals = f(G)
    best, arg = np.inf, G[0]
    for i in np.argsort(vals)[:5]:
        res = minimize(f, G[i], method="Nelder-Mead", options={"xatol": 1e-10, "fatol": 1e-16})
        if float(res.fun) < best:
            best, arg = float(res.fun), np.asarray(res.x, float)
    return best, arg


def instance(rng: np.random.Generator, k: int) -> dict:
    n = int(rng.integers(4, 9))
    coplanar = k % 2 == 0
    A = np.column_stack(
        [
            rng.uniform(-4, 4, n),
            rng.uniform(-4, 4, n),
            rng.uniform(1.5, 1.7, n) if coplanar else rng.uniform(0.3, 3.0, n),
        ]
    )
    z_true = rng.uniform(0.5, 2.5)
    x = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), z_true])
    sigma = float(rng.choice([0.03, 0.1]))
    r = np.linalg.norm(A - x, axis=1) + sigma * rng.normal(size=n)
    frac = float(rng.choice([0.0, 0.2, 0.4]))
    n_out = int(np.floor(frac * n))
    bad = rng.choice(n, n_out, replace=False)
    r[bad] += rng.uniform(0.3, 2.5, n_out)
    sh = float(rng.choice([0.02, 0.05, 0.1]))
    mode = str(rng.choice(["right", "noisy", "wrong"]))
    z0 = z_true if mode == "right" else z_true + (sh * rng.normal() if mode == "noisy" else 0.0)
    if mode == "wrong":
        z0 = z_true + float(rng.choice([-1, 1])) * rng.uniform(0.3, 1.0)
    return {
        "anchors": A,
        "ranges": np.maximum(r, 0.0),
        "sigmas": np.full(n, sigma),
        "truth": x,
        "z0": float(z0),
        "sh": sh,
        "family": f"{'coplanar' if coplanar else 'spread'}/{mode}/out{frac:.1f}",
    }


def run(n: int, seed: int) -> dict:
    from autotight_ros.estimators import EstimatorConfig, RangeLocalizer
    from autotight_ros.estimators.range_robust import RobustRangeConfig, RobustRangeLocalizer
    from autotight_ros.types import PointMap

    rng = np.random.default_rng(seed)
    n_cert = n_trusted = 0
    false, far = [], []
    for k in range(n):
        inst = instance(rng, k)
        A, r, s = inst["anchors"], inst["ranges"], inst["sigmas"]
        ids = np.arange(len(r))
        loc = RobustRangeLocalizer(
            RangeLocalizer(PointMap(ids=ids, points=A), EstimatorConfig()),
            RobustRangeConfig(
                tag_height_m=inst["z0"],
                tag_height_sigma_m=inst["sh"],
                max_error_m=1.0,
                influence_gate=k % 3 == 0,
            ),
        )
        e = loc.localize(ids, r, sigmas=s)
        if not e.certified or e.position is None:
            continue
        n_cert += 1
        n_trusted += bool(e.trusted)
        f = oracle_cost(A, r, s, inst["z0"], inst["sh"])
        c_fix = f(np.asarray(e.position, float)[:2])
        lo, hi = A[:, :2].min(axis=0) - 10.0, A[:, :2].max(axis=0) + 10.0
        c_min, p_min = oracle_min(f, lo, hi)
        dist = float(np.linalg.norm(p_min - np.asarray(e.position, float)[:2]))
        if c_min < c_fix - 1e-6 * max(abs(c_fix), 1e-12) and dist > e.radius_pos_m:
            false.append({"k": k, "family": inst["family"], "fix": c_fix, "oracle": c_min})
        err = float(np.linalg.norm(np.asarray(e.position, float) - inst["truth"]))
        if e.trusted and err > 1.0:
            far.append({"k": k, "family": inst["family"], "error_m": err})
    return {
        "n": n,
        "seed": seed,
        "certified": n_cert,
        "trusted": n_trusted,
        "false_certificates": len(false),
        "false": false,
        "trusted_over_1m": far,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=300)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None)
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    res = run(a.n, a.seed)
    res["seconds"] = time.perf_counter() - t0
    res["command"] = "python tools/range_height_soundness.py " + " ".join(argv or sys.argv[1:])
    text = json.dumps(res, indent=1)
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text)
    print(text)
    return 1 if res["false_certificates"] else 0


if __name__ == "__main__":
    sys.exit(main())
