"""Where the TLS range-only relaxation (problems/range_tls.py) is tight, with the shipped templates.

    python tools/range_tls_study.py --sizes 4 5 6 8 12 16 --fractions 0 0.2 0.4 --trials 1 \
        --out tools/results/range_tls_study.json
    python tools/range_tls_study.py --sizes 4 5 --fractions 0 0.2 0.4 --trials 1 --domain \
        --out tools/results/range_tls_study_domain.json
    python tools/range_tls_study.py --sizes 4 5 6 8 12 16 --fractions 0 0.1 0.2 0.3 0.4 \
        --trials 1 --reuse tools/results/range_tls/*.json --out tools/results/range_tls_study.json

(the last one copies the rows of the parts under tools/results/range_tls/ instead of solving the
same instances again; without ``--reuse`` it solves every cell).

For each number of anchors N and outlier fraction: random setups of the learning example (unit
box, noise 1e-2, NLOS-like outliers +0.5..1.5 box), the local TLS solution from ground truth, the
templates of ``config/templates/range-tls.json`` applied to the size-N lifter (paper 000 V-C), the
SDP (Clarabel, learning settings; ``--kkt faer`` by default, the supernodal KKT solver of the
robust problems) and its cost / rank tightness (learning thresholds). ``n_null_analytic`` is the
dimension of all quadratic relations of the lifting, ``vech(5 + 5N) - 14 (1 + N + N(N-1)/2)``
(14 independent quadratic monomials of ``[h, x, z]``, times each indicator monomial of degree
<= 2), so ``n_constraints == n_null_analytic + 1`` says the templates give every constraint
there is. ``twin_gap`` (N - n_out = 3 only): TLS cost of the mirror image of the inlier fit
across the plane of the three inlier anchors, minus the local cost; ~0 means two global minima.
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

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def n_null_analytic(n: int) -> int:
    """Dimension of the quadratic relations of the range-TLS lifting with n anchors."""
    dim = 5 + 5 * n
    return dim * (dim + 1) // 2 - 14 * (1 + n + n * (n - 1) // 2)


def twin_gap(lifter, meas, theta) -> float | None:
    """Cost of the mirror twin of theta's position across its inlier anchors' plane, minus the
    cost at theta (only when exactly three ranges are inliers: then both fit them equally)."""
    from autotight_ros.problems.range_tls import tls_local_solve

    inl = np.flatnonzero(np.asarray(theta[3:]) > 0)
    if len(inl) != 3:
        return None
    a = np.asarray(meas.anchors, float)[inl]
    nrm = np.cross(a[1] - a[0], a[2] - a[0])
    nrm /= np.linalg.norm(nrm)
    p = np.asarray(theta[:3], float)
    mirror = p - 2.0 * ((p - a[0]) @ nrm) * nrm
    twin = tls_local_solve(lifter, meas, np.concatenate([mirror, theta[3:]]))
    return float(lifter.cost(meas, twin) - lifter.cost(meas, theta))


def study(
    sizes,
    fractions,
    trials: int,
    templates: Path,
    kkt: str = "faer",
    out: Path | None = None,
    domain: bool = False,
    reuse: dict | None = None,
) -> list[dict]:
    """Rows per (N, fraction, trial); ``reuse`` maps such keys (and ``domain``) to rows of an
    earlier run of the same instance (same seed), which are copied instead of solved again."""
    import dataclasses

    from autotight_ros.constraints.templates import load_templates
    from autotight_ros.learning.tightness import LEARNING_SDP_SETTINGS, check_tightness, make_setup
    from autotight_ros.problems.range_tls import RangeTLSLifter, tls_local_solve

    settings = dataclasses.replace(LEARNING_SDP_SETTINGS, direct_solve_method=kkt)

    tset = load_templates(templates)
    rows = []
    for n in sizes:
        lifter = RangeTLSLifter(n_anchors=n, box=1.0)
        mats, t_apply = None, 0.0
        for frac in fractions:
            for trial in range(trials):
                key = (n, round(float(frac), 6), trial, bool(domain))
                if reuse and key in reuse:
                    rows.append(dict(reuse[key]))
                    print(json.dumps(rows[-1]), flush=True)
                    continue
                if mats is None:
                    t0 = time.perf_counter()
                    mats = tset.apply(lifter, subset="all")
                    t_apply = time.perf_counter() - t0
                rng = np.random.default_rng(1000 * n + 100 * int(100 * frac) + trial)

                def simulate(r, lf=lifter, fr=frac):
                    return lf.simulate(r, noise=1e-2, outlier_fraction=fr)

                def local(m, init, lf=lifter):
                    return tls_local_solve(lf, m, init)

                ineq = lifter.get_B_domain() if domain else None
                setup = make_setup(
                    lifter, simulate, local, rng, settings=settings, inequalities=ineq
                )
                th_hat = lifter.theta_from_x(setup.x_hat)
                t0 = time.perf_counter()
                res = check_tightness(setup, mats)
                rows.append(
                    {
                        "n_anchors": n,
                        "outlier_fraction": frac,
                        "trial": trial,
                        "dim": lifter.dim,
                        "domain": domain,
                        "n_outliers": int(np.sum(setup.theta_gt[3:] < 0)),
                        "n_constraints": len(mats) + 1,
                        "n_null_analytic": n_null_analytic(n),
                        "local_outliers": int(np.sum(th_hat[3:] < 0)),
                        "twin_gap": twin_gap(lifter, setup.measurements, th_hat),
                        "cost_tight": bool(res.cost_tight),
                        "rank_tight": bool(res.rank_tight),
                        "rdg": float(res.rdg),
                        "svr": float(res.svr),
                        "status": res.status,
                        "t_apply_s": t_apply,
                        "h_min_eig": float(res.h_min_eig),
                        "x_hat_sq": float(setup.x_hat @ setup.x_hat),
                        "t_sdp_s": time.perf_counter() - t0,
                    }
                )
                print(json.dumps(rows[-1]), flush=True)
                if out is not None:  # after every row, so a stopped run keeps what it measured
                    _write(out, rows, partial=True)
    return rows


def _write(out: Path, rows: list, partial: bool) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = " ".join(["tools/range_tls_study.py"] + sys.argv[1:])
    out.write_text(json.dumps({"command": cmd, "partial": partial, "rows": rows}, indent=1))


def table(rows: list[dict]) -> str:
    """Markdown table of study rows: one line per row, then cost-/rank-tight counts per N."""
    out = [
        "| N | outlier fraction | n_out | cost-tight | rank-tight | RDG | SVR | status | SDP s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(rows, key=lambda r: (r["n_anchors"], r["outlier_fraction"], r["trial"])):
        out.append(
            f"| {r['n_anchors']} | {100 * r['outlier_fraction']:.0f} % | {r['n_outliers']} | "
            f"{'yes' if r['cost_tight'] else 'no'} | {'yes' if r['rank_tight'] else 'no'} | "
            f"{r['rdg']:.2g} | {r['svr']:.3g} | {r['status']} | {r['t_sdp_s']:.1f} |"
        )
    return "\n".join(out)


def grid(rows: list[dict]) -> str:
    """Markdown grid N x outlier fraction, each cell 'cost-tight / rank-tight (RDG)' per trial."""
    ns = sorted({r["n_anchors"] for r in rows})
    fs = sorted({r["outlier_fraction"] for r in rows})
    yn = {True: "yes", False: "no"}
    out = ["| N | " + " | ".join(f"{100 * f:.0f} %" for f in fs) + " |"]
    out.append("|---" * (len(fs) + 1) + "|")
    for n in ns:
        cells = []
        for f in fs:
            rs = [r for r in rows if r["n_anchors"] == n and r["outlier_fraction"] == f]
            cells.append(
                ", ".join(
                    f"{yn[r['cost_tight']]} / {yn[r['rank_tight']]} ({r['rdg']:.1e})" for r in rs
                )
                or "-"
            )
        out.append(f"| {n} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[4, 6, 8, 12, 16])
    p.add_argument("--fractions", type=float, nargs="+", default=[0.0, 0.2, 0.4])
    p.add_argument("--trials", type=int, default=2)
    p.add_argument("--templates", type=Path, default=REPO / "config/templates/range-tls.json")
    p.add_argument("--kkt", choices=("faer", "qdldl"), default="faer", help="Clarabel KKT solver")
    p.add_argument(
        "--domain",
        action="store_true",
        help="impose |x| <= R and its products with h +- theta_k (RangeTLSLifter.get_B_domain)",
    )
    p.add_argument(
        "--reuse",
        type=Path,
        nargs="*",
        default=[],
        help="JSON files of earlier runs: their rows of the same (N, fraction, trial, domain), "
        "i.e. the same instance, are copied (marked reused_from) instead of solved again",
    )
    p.add_argument("--out", type=Path, help="JSON written after every row (required to solve)")
    p.add_argument("--table", type=Path, help="print the markdown table of this JSON and exit")
    a = p.parse_args(argv)
    if a.table is not None:
        rows = json.loads(a.table.read_text())["rows"]
        print(grid(rows) + "\n\n" + table(rows))
        return 0
    if a.out is None:
        p.error("--out is required")
    reuse = {}
    for f in a.reuse:
        for r in json.loads(f.read_text())["rows"]:
            key = (
                r["n_anchors"],
                round(r["outlier_fraction"], 6),
                r["trial"],
                r.get("domain", False),
            )
            reuse[key] = {**r, "reused_from": r.get("reused_from", str(f))}
    rows = study(a.sizes, a.fractions, a.trials, a.templates, a.kkt, a.out, a.domain, reuse)
    _write(a.out, rows, partial=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
