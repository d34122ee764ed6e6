"""Red team of the certified lower bound under extreme weights, with an oracle of its own
(``tools/extreme_weights_redteam.py`` is its command line; ``test/test_extreme_weights.py``).

Families (seeded): range-only with per-range sigmas log-uniform over a span of 8, 10 or 12
orders of magnitude in the weights (w ~ 1/sigma^2), anchors in general position or coplanar
(a ceiling), and matrix-weighted Wahba with isotropic or anisotropic weights spanning 8 to 19
orders, landmarks in general position or coplanar. Every problem goes through every strategy
(range: z and y lifting x local_certify / sdp / local_certify without SDP fallback, primary
and template constraints; Wahba: local_certify / sdp / no fallback / eps-SDP first).

Oracle (this module, plain numpy + scipy; the package is imported only to run the estimators
under test, in :func:`estimators` and :func:`_estimate`): its own cost (weighted eq 26 of paper
000 with w = 1 / (4 sigma^2 (d^2 + sigma^2)); paper 001 eq 18 e^T W e), a grid (range:
positions; Wahba: rotations with the weighted least-squares translation) and multi-start
Levenberg-Marquardt (scipy.optimize.least_squares, method "lm"), the published estimate being one
more start, so the oracle's optimum f* is never above the cost of the published pose.

Checked for every certified answer (stated precision REL_TOL, ABS_TOL):
- ``bound``: dual_cost <= f* (1 + REL_TOL) + ABS_TOL (the lower bound holds);
- ``cost``: |cost - f(published pose)| <= REL_TOL f + ABS_TOL (published cost = cost of the pose);
- ``radius``: the oracle's minimiser lies within radius_pos_m (+1e-6 m) of the estimate.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

#: stated precision of the checks (relative to the cost, plus an absolute floor)
REL_TOL = 1e-9
ABS_TOL = 1e-12
RADIUS_TOL_M = 1e-6


# ----------------------------------------------------------------------------- oracle: range
def o_range_weights(d: np.ndarray, sig: np.ndarray) -> np.ndarray:
    """w_k = 1 / (4 sigma_k^2 (d_k^2 + sigma_k^2)) (weighted eq 26, docs/certificate-radius.md)."""
    v = sig * sig
    return 1.0 / (4.0 * v * (d * d + v))


def o_range_res(p: np.ndarray, anchors: np.ndarray, d: np.ndarray, w: np.ndarray) -> np.ndarray:
    diff = anchors - p[None, :]
    return np.sqrt(w) * (d * d - np.einsum("ij,ij->i", diff, diff))


def o_range_cost(p, anchors, d, w) -> float:
    r = o_range_res(np.asarray(p, dtype=float), anchors, d, w)
    return float(r @ r)


def o_range_min(anchors, d, w, extra_starts) -> tuple[float, np.ndarray]:
    """Grid (9^3 over the anchors' box grown by the largest range, the best 12 kept, plus each
    reflected through the anchors' mean plane and the extra starts) + LM from each."""
    lo = anchors.min(axis=0) - d.max()
    hi = anchors.max(axis=0) + d.max()
    g = [np.linspace(lo[i], hi[i], 9) for i in range(3)]
    P = np.stack(np.meshgrid(*g, indexing="ij"), axis=-1).reshape(-1, 3)
    c = np.array([o_range_cost(p, anchors, d, w) for p in P])
    starts = [P[i] for i in np.argsort(c)[:12]]
    cen = anchors.mean(axis=0)
    _, _, vt = np.linalg.svd(anchors - cen)
    nrm = vt[-1]
    starts += [s - 2.0 * ((s - cen) @ nrm) * nrm for s in list(starts)]
    starts += [np.asarray(s, dtype=float) for s in extra_starts]
    best = (np.inf, None)
    for s in starts:
        sol = least_squares(
            o_range_res, s, args=(anchors, d, w), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15
        )
        f = o_range_cost(sol.x, anchors, d, w)
        if f < best[0]:
            best = (f, sol.x.copy())
    return best  # type: ignore[return-value]


# ----------------------------------------------------------------------------- oracle: Wahba
def o_rot(v: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector v (scipy's exponential map)."""
    return Rotation.from_rotvec(np.asarray(v, dtype=float)).as_matrix()


def o_sqrt_w(W: np.ndarray) -> np.ndarray:
    """S_k with S_k^T S_k = W_k (symmetric square root, eigen-decomposition per landmark)."""
    S = np.empty_like(W)
    for k in range(len(W)):
        ev, V = np.linalg.eigh(0.5 * (W[k] + W[k].T))
        S[k] = (V * np.sqrt(np.maximum(ev, 0.0))) @ V.T
    return S


def o_wahba_cost(C, t, m, pts, W) -> float:
    """sum_k e_k^T W_k e_k, e_k = p_k - C m_k + t (paper 001 eq 18)."""
    e = pts - m @ np.asarray(C).T + np.asarray(t)[None, :]
    return float(np.einsum("ki,kij,kj->", e, W, e))


def _w_res(q, m, pts, S, C0) -> np.ndarray:
    C = o_rot(q[:3]) @ C0
    e = pts - m @ C.T + q[3:][None, :]
    return np.einsum("kij,kj->ki", S, e).reshape(-1)


def _best_t(C, m, pts, W) -> np.ndarray:
    """argmin_t of the cost for fixed C: (sum W) t = sum W (C m - p)."""
    A = W.sum(axis=0)
    b = np.einsum("kij,kj->i", W, m @ C.T - pts)
    return np.linalg.lstsq(A, b, rcond=None)[0]


def o_wahba_min(m, pts, W, extra_starts, n_grid: int = 400) -> tuple[float, np.ndarray, np.ndarray]:
    """Rotations (seeded random, 400) with their best translation, the best 10 kept plus the
    extra starts, LM over (rotation-vector increment, t) from each."""
    rng = np.random.default_rng(12345)
    S = o_sqrt_w(W)
    cands = []
    for _ in range(n_grid):
        q = rng.normal(size=4)  # (w, x, y, z): uniform on SO(3) once normalised
        C = Rotation.from_quat(q[[1, 2, 3, 0]]).as_matrix()  # scipy: scalar last
        t = _best_t(C, m, pts, W)
        cands.append((o_wahba_cost(C, t, m, pts, W), C, t))
    cands.sort(key=lambda r: r[0])
    starts = [(C, t) for _, C, t in cands[:10]] + list(extra_starts)
    best: tuple[float, Any, Any] = (np.inf, None, None)
    for C0, t0 in starts:
        sol = least_squares(
            _w_res,
            np.concatenate([np.zeros(3), t0]),
            args=(m, pts, S, C0),
            method="lm",
            xtol=1e-15,
            ftol=1e-15,
            gtol=1e-15,
        )
        C = o_rot(sol.x[:3]) @ C0
        f = o_wahba_cost(C, sol.x[3:], m, pts, W)
        if f < best[0]:
            best = (f, C, sol.x[3:].copy())
    return best


# ----------------------------------------------------------------------------- families
def range_problem(rng, span: float, coplanar: bool) -> dict:
    """6-9 anchors in a 6 m room (coplanar: all on the ceiling z = 3), tag inside; sigmas
    log-uniform with sigma_max / sigma_min = 10^(span / 2) (weights span ~ 10^span)."""
    n = int(rng.integers(6, 10))
    anchors = rng.uniform(0.0, 6.0, size=(n, 3))
    if coplanar:
        anchors[:, 2] = 3.0
    tag = np.array([*rng.uniform(1.0, 5.0, size=2), rng.uniform(0.5, 2.5)])
    lo = float(rng.uniform(-6.0, -4.0))
    sig = 10.0 ** rng.uniform(lo, lo + span / 2.0, size=n)
    sig[0], sig[1] = 10.0**lo, 10.0 ** (lo + span / 2.0)  # the span is attained
    d = np.abs(np.linalg.norm(anchors - tag, axis=1) + sig * rng.normal(size=n))
    return {"anchors": anchors, "ranges": d, "sigmas": sig, "truth": tag}


def wahba_problem(rng, span: float, coplanar: bool, aniso: bool, lo_max: float = -8.0) -> dict:
    """9 landmarks in a 1 m cube 3 m ahead (coplanar: on one plane), weights spanning 10^span
    from 10^lo, lo uniform in [lo_max - 2, lo_max] (isotropic w_k I, or anisotropic
    R diag(w_k, w_k / 10^(span/4), w_k) R^T); the points are drawn with those covariances."""
    n = 9
    C = o_rot(rng.normal(size=3))
    pos = rng.uniform(-1.0, 1.0, size=3)
    p_cam = np.array([0.0, 0.0, 3.0]) + rng.uniform(-0.5, 0.5, size=(n, 3))
    if coplanar:
        p_cam[:, 2] = 3.0
    t = C @ pos
    m = (p_cam + t) @ C  # m = C^T (p_cam + t): camera point = C m - t
    lo = float(rng.uniform(lo_max - 2.0, lo_max))
    w = 10.0 ** rng.uniform(lo, lo + span, size=n)
    w[0], w[1] = 10.0**lo, 10.0 ** (lo + span)
    W = np.empty((n, 3, 3))
    pts = np.empty((n, 3))
    for k in range(n):
        R = o_rot(rng.normal(size=3)) if aniso else np.eye(3)
        ev = np.array([w[k], w[k] / 10.0 ** (span / 4.0), w[k]]) if aniso else np.full(3, w[k])
        W[k] = (R * ev) @ R.T
        pts[k] = p_cam[k] + R @ (rng.normal(size=3) / np.sqrt(ev))
    return {"landmarks": m, "points": pts, "weights": W, "truth_C": C, "truth_t": t}


FAMILIES: dict[str, Callable] = {
    "range_general_8": lambda r: range_problem(r, 8.0, False),
    "range_general_12": lambda r: range_problem(r, 12.0, False),
    "range_coplanar_10": lambda r: range_problem(r, 10.0, True),
    "range_general_10": lambda r: range_problem(r, 10.0, False),
    "wahba_iso_12": lambda r: wahba_problem(r, 12.0, False, False),
    "wahba_iso_14_heavy": lambda r: wahba_problem(r, 14.0, False, False, -3.0),
    "wahba_iso_19": lambda r: wahba_problem(r, 18.7, False, False),
    "wahba_aniso_10": lambda r: wahba_problem(r, 10.0, False, True, -2.0),
    "wahba_coplanar_12": lambda r: wahba_problem(r, 12.0, True, False),
}

#: (problem, name) -> EstimatorConfig keywords: every strategy of estimators/config.py, both
#: range liftings, the SDP fallback on and off, the eps-SDP, primary and template constraints
STRATEGIES: dict[str, dict[str, dict]] = {
    "range": {
        f"{lift}_{name}": {"range_lifting": lift, **kw}
        for lift in ("z", "y")
        for name, kw in (
            ("local", {"constraints": "primary"}),
            ("local_templates", {"constraints": "templates"}),
            ("local_nofallback", {"constraints": "primary", "sdp_fallback": False}),
            ("sdp", {"constraints": "primary", "strategy": "sdp"}),
        )
    },
    "wahba": {
        "local": {},
        "local_nofallback": {"sdp_fallback": False},
        "local_eps_sdp": {"certificate_sdp": True},
        "sdp": {"strategy": "sdp"},
    },
}


def estimators() -> dict[str, dict[str, Any]]:
    """One estimator per (problem, strategy), built once (the package is imported only here)."""
    from autotight_ros.estimators import EstimatorConfig, RangeOnlyEstimator, WahbaEstimator

    out: dict[str, dict[str, Any]] = {"range": {}, "wahba": {}}
    for name, kw in STRATEGIES["range"].items():
        out["range"][name] = RangeOnlyEstimator(EstimatorConfig(**kw))
    for name, kw in STRATEGIES["wahba"].items():
        out["wahba"][name] = WahbaEstimator(EstimatorConfig(**kw))
    return out


def _estimate(est, kind: str, prob: dict):
    from autotight_ros.types import RangeMeasurements, WahbaMeasurements

    if kind == "range":
        meas = RangeMeasurements(
            anchors=prob["anchors"], ranges=prob["ranges"], sigmas=prob["sigmas"]
        )
    else:
        meas = WahbaMeasurements(
            landmarks=prob["landmarks"], points=prob["points"], weights=prob["weights"]
        )
    return est.estimate(meas)


def judge_problem(kind: str, prob: dict, ests: dict[str, Any]) -> list[dict]:
    """Run every strategy on ``prob``, then the oracle (published poses as extra starts), and
    check each certified answer."""
    answers = {name: _estimate(est, kind, prob) for name, est in ests.items()}
    if kind == "range":
        a, d = prob["anchors"], prob["ranges"]
        w = o_range_weights(d, prob["sigmas"])
        starts = [prob["truth"]] + [e.position for e in answers.values() if e.position is not None]
        f_star, p_star = o_range_min(a, d, w, starts)
    else:
        m, pts, W = prob["landmarks"], prob["points"], prob["weights"]
        starts = [(prob["truth_C"], prob["truth_t"])] + [
            (e.pose.C, e.pose.t) for e in answers.values() if e.pose is not None
        ]
        f_star, C_star, t_star = o_wahba_min(m, pts, W, starts)
        p_star = C_star.T @ t_star
    rows = []
    for name, e in answers.items():
        row: dict[str, Any] = {
            "strategy": name,
            "status": str(e.status),
            "certified": bool(e.certified),
            "cost": float(e.cost),
            "dual_cost": float(e.dual_cost),
            "f_star": float(f_star),
            "radius_pos_m": float(e.radius_pos_m),
            "refused_span": "weights span" in e.reason,
        }
        if e.position is not None:
            if kind == "range":
                f_pub = o_range_cost(e.position, a, d, w)
            else:
                f_pub = o_wahba_cost(e.pose.C, e.pose.t, m, pts, W)
            row["f_published"] = f_pub
            row["dist_to_oracle_m"] = float(np.linalg.norm(np.asarray(e.position) - p_star))
        tol = REL_TOL * abs(f_star) + ABS_TOL
        row["bound_violation"] = bool(e.certified and e.dual_cost > f_star + tol)
        row["bound_excess_rel"] = float((e.dual_cost - f_star) / max(abs(f_star), 1e-300))
        row["cost_mismatch"] = bool(
            e.certified and not abs(e.cost - row["f_published"]) <= REL_TOL * abs(f_pub) + ABS_TOL
        )
        row["radius_violation"] = bool(
            e.certified and row["dist_to_oracle_m"] > e.radius_pos_m + RADIUS_TOL_M
        )
        rows.append(row)
    return rows


def run(n: int, seed: int, families: list[str] | None = None) -> dict:
    """n problems per family; returns the summary and the rows."""
    ests = estimators()
    rng = np.random.default_rng(seed)
    summary: dict[str, dict] = {}
    details = []
    for fam in families or list(FAMILIES):
        kind = "range" if fam.startswith("range") else "wahba"
        s = summary.setdefault(
            fam,
            {
                "problems": 0,
                "decisions": 0,
                "certified": 0,
                "refused_span": 0,
                "bound": 0,
                "cost": 0,
                "radius": 0,
            },
        )
        s["max_bound_excess_rel_certified"] = s.get("max_bound_excess_rel_certified", -np.inf)
        for i in range(n):
            prob = FAMILIES[fam](rng)
            rows = judge_problem(kind, prob, ests[kind])
            s["problems"] += 1
            for row in rows:
                s["decisions"] += 1
                s["certified"] += row["certified"]
                s["refused_span"] += row["refused_span"]
                s["bound"] += row["bound_violation"]
                s["cost"] += row["cost_mismatch"]
                s["radius"] += row["radius_violation"]
                if row["certified"]:
                    s["max_bound_excess_rel_certified"] = max(
                        s["max_bound_excess_rel_certified"], row["bound_excess_rel"]
                    )
                details.append({"family": fam, "index": i, **row})
    total = {
        k: int(sum(s[k] for s in summary.values()))
        for k in ("problems", "decisions", "certified", "refused_span", "bound", "cost", "radius")
    }
    return {"summary": summary, "total": total, "details": details}
