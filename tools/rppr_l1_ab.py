"""Eq 25 (learning/reduce.l1_order) against its CVXPY formulation of an earlier commit, on the
same range-TLS instances (the seeds of tools/range_tls_study.py), interleaved A B A B.

    python tools/rppr_l1_ab.py --ref ac5ad21 --out tools/results/rppr_learning/l1_ab.json

``--ref``: a commit whose ``learning/reduce.py`` still models eq 25 in CVXPY (loaded from
``git show``, not installed). Reports wall seconds, status and |lambda|_1 of each.
"""

from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import importlib.util  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from autotight_ros.constraints.templates import load_templates  # noqa: E402
from autotight_ros.learning import reduce as direct  # noqa: E402
from autotight_ros.learning.tightness import LEARNING_SDP_SETTINGS, make_setup  # noqa: E402
from autotight_ros.problems.range_tls import RangeTLSLifter, tls_local_solve  # noqa: E402


def load_ref(commit: str):
    """learning/reduce.py of ``commit`` as a module (read-only, from git)."""
    src = subprocess.run(
        ["git", "-C", str(REPO), "show", f"{commit}:autotight_ros/learning/reduce.py"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    path = Path(tempfile.mkdtemp()) / "reduce_ref.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("reduce_ref", path)
    mod = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    sys.modules["reduce_ref"] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ref", default="ac5ad21")
    ap.add_argument("--cases", nargs="+", default=["4:0.2", "6:0.4", "8:0.3"], help="N:fraction")
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    ref = load_ref(a.ref)
    tset = load_templates(REPO / "config/templates/range-tls.json")
    rows = []
    for case in a.cases:
        n, frac = int(case.split(":")[0]), float(case.split(":")[1])
        lf = RangeTLSLifter(n_anchors=n)
        mats = tset.apply(lf, subset="all")
        setup = make_setup(
            lf,
            lambda r, lf=lf, fr=frac: lf.simulate(r, noise=1e-2, outlier_fraction=fr),
            lambda m, i, lf=lf: tls_local_solve(lf, m, i),
            np.random.default_rng(1000 * n + 100 * int(100 * frac)),
            settings=LEARNING_SDP_SETTINGS,
        )
        for name, mod in (("cvxpy", ref), ("direct", direct)) * 2:
            t0 = time.perf_counter()
            r = mod.l1_order(setup, mats)
            rows.append(
                {
                    "n_anchors": n,
                    "outlier_fraction": frac,
                    "n_constraints": len(mats),
                    "impl": name,
                    "seconds": time.perf_counter() - t0,
                    "status": r.status,
                    "l1_norm": float(np.abs(r.lam).sum()),
                }
            )
            print(json.dumps(rows[-1]), flush=True)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    cmd = " ".join(["tools/rppr_l1_ab.py"] + sys.argv[1:])
    a.out.write_text(json.dumps({"command": cmd, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
