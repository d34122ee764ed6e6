"""Optimality certificate of a candidate x_hat (paper 000 eq 9; paper 000 VII-C).

A candidate is globally optimal if multipliers (rho, lam) give ``H(rho, lam) x_hat = 0`` and
``H >= 0``. We find multipliers in two stages:

1. ``least_squares`` (fast path, no SDP): the min-norm least-squares solution of the linear system
   ``H(rho, lam) x_hat = 0``, i.e. ``[A0 x_hat, A_1 x_hat, ...] y = -Q x_hat``.
2. ``family_newton`` (no SDP, only with redundant constraints): a few barrier-Newton steps over the
   affine family of multipliers solving (1), see ``multiplier_search.py``.
3. ``eps_sdp`` (optional): the epsilon-relaxed feasibility SDP of paper 000 VII-C,
   ``min eps s.t. |H x_hat| <= eps 1, H >= 0``, searched over the whole affine family of
   multipliers (only useful when they are not unique, i.e. with redundant constraints).

Soundness does not rest on either stage being exact: whatever multipliers they return, the bound
``f* >= -rho - max(0, -lambda_min(H)) B`` (``B >= |x*|^2``, see ``result.certified_lower_bound``)
is a valid lower bound on the QCQP optimum, and the candidate (which must be feasible, its true
cost ``q_hat = x_hat^T Q x_hat``) is certified only if ``(q_hat - bound) / max(|q_hat|, floor) <=
rdg_max`` and ``|H x_hat|_inf <= eps_max`` (both on the problem scaled to ``||Q||_F = 1``).
A local minimum has a gap of the order of its excess cost and is therefore never certified.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Optional

import clarabel
import numpy as np
import scipy.sparse as sp

from autotight_ros.sdp.conditioning import ConstraintSet, as_dense, q_scale_of
from autotight_ros.sdp.fast import clarabel_settings, status_name
from autotight_ros.sdp.multiplier_search import search_multipliers
from autotight_ros.sdp.result import certified_lower_bound, rdg
from autotight_ros.sdp.settings import SdpSettings, TightnessThresholds
from autotight_ros.sdp.svec import svec


@dataclass
class Certificate:
    certified: bool
    eps: float             # |H x_hat|_inf on the conditioned problem (paper 000 VII-C)
    min_eig: float         # lambda_min(H) on the conditioned problem
    rho: float
    lam: Optional[np.ndarray]
    H: Optional[np.ndarray]  # certificate matrix in the caller's units
    dual_cost: float       # certified lower bound on the optimum (caller's units)
    rdg: float             # (q_hat - dual_cost) / max(|q_hat|, floor)
    method: str            # "projected" | "least_squares" | "family_newton" | "eps_sdp" | "none"
    cost: float = float("nan")  # q_hat = x_hat^T Q x_hat
    reason: str = ""
    solve_ms: float = float("nan")


class Certifier:
    """Certifies candidates for one constraint set (conditioning precomputed once)."""

    def __init__(self, A0, As, thresholds: TightnessThresholds | None = None,
                 settings: SdpSettings | None = None):
        self.thresholds = thresholds or TightnessThresholds()
        self.settings = settings or SdpSettings()
        self.constraints = ConstraintSet.build(A0, As)
        self._mats_flat = self.constraints.mats.reshape(len(self.constraints.mats), -1)
        self._svec_mats = None

    @property
    def has_redundancy(self) -> bool:
        """More multipliers than equations in H x = 0: the multipliers are not unique."""
        return len(self.constraints.mats) > self.constraints.n

    def certify(self, Q, x_hat, x_norm_sq_bound: Optional[float] = None,
                use_sdp: bool = True, multipliers: Optional[tuple] = None) -> Certificate:
        """Certificate of x_hat. ``multipliers=(rho, lam)`` (e.g. from an SDP solve with the same
        constraint set) are first corrected by the smallest change that makes H x_hat = 0 hold in
        the least-squares sense (``projected`` method); then the min-norm solution is tried."""
        t0 = time.perf_counter()
        cons, thr = self.constraints, self.thresholds
        Q = as_dense(Q)
        x = np.asarray(x_hat, dtype=float).reshape(-1)
        if Q.shape != (cons.n, cons.n) or len(x) != cons.n:
            raise ValueError(f"Q {Q.shape} / x_hat {x.shape} do not match dimension {cons.n}")
        q_scale = q_scale_of(Q)
        Qn = Q / q_scale
        cost_n = float(x @ Qn @ x)
        MX = np.einsum("kij,j->ki", cons.mats, x)          # (m, n): row k = M_k x
        viol = MX @ x
        viol[0] -= 1.0 / cons.norms[0]
        if not np.all(np.isfinite(x)) or np.max(np.abs(viol)) > thr.feasibility_tol:
            return Certificate(False, float("nan"), float("nan"), float("nan"), None, None,
                               float("nan"), float("inf"), "none", cost_n * q_scale,
                               reason=f"candidate infeasible (max |x^T A x - b| = "
                                      f"{np.max(np.abs(viol)):.2e})",
                               solve_ms=(time.perf_counter() - t0) * 1e3)
        cert = None
        if multipliers is not None:
            y0 = self._conditioned_multipliers(multipliers, q_scale)
            dy = np.linalg.lstsq(MX.T, -(Qn @ x) - MX.T @ y0, rcond=None)[0]
            cert = self._evaluate(Qn, q_scale, x, cost_n, y0 + dy, x_norm_sq_bound, "projected")
        if cert is None or not cert.certified:
            y = np.linalg.lstsq(MX.T, -(Qn @ x), rcond=None)[0]
            cert_ls = self._evaluate(Qn, q_scale, x, cost_n, y, x_norm_sq_bound, "least_squares")
            if cert is None or cert_ls.certified or cert_ls.rdg < cert.rdg:
                cert = cert_ls
            if not cert.certified and self.has_redundancy:
                y_fam = search_multipliers(Qn, x, MX, cons.mats, y)
                if y_fam is not None:
                    cert_fam = self._evaluate(Qn, q_scale, x, cost_n, y_fam, x_norm_sq_bound,
                                              "family_newton")
                    if cert_fam.certified or cert_fam.rdg < cert.rdg:
                        cert = cert_fam
        if not cert.certified and use_sdp and self.has_redundancy:
            y_sdp = self._eps_sdp(Qn, x, MX)
            if y_sdp is not None:
                cert_sdp = self._evaluate(Qn, q_scale, x, cost_n, y_sdp, x_norm_sq_bound, "eps_sdp")
                if cert_sdp.certified or cert_sdp.rdg < cert.rdg:
                    cert = cert_sdp
        cert.solve_ms = (time.perf_counter() - t0) * 1e3
        return cert

    def _conditioned_multipliers(self, multipliers, q_scale) -> np.ndarray:
        rho, lam = multipliers
        cons = self.constraints
        lam = np.asarray(lam, dtype=float).reshape(-1)
        if len(lam) != cons.n_input:
            raise ValueError(f"got {len(lam)} multipliers for {cons.n_input} constraints")
        y = np.concatenate([[float(rho)], lam[cons.kept]])
        return y * cons.norms / q_scale

    def _evaluate(self, Qn, q_scale, x, cost_n, y, bound, method) -> Certificate:
        cons, thr = self.constraints, self.thresholds
        Hn = Qn + (y @ self._mats_flat).reshape(cons.n, cons.n)
        eps = float(np.max(np.abs(Hn @ x)))
        lower_n, min_eig = certified_lower_bound(Hn, y[0] / cons.norms[0], bound)
        gap_rdg = rdg(cost_n, lower_n, floor=thr.rdg_floor_rel)
        certified = bool(gap_rdg <= thr.rdg_max and eps <= thr.eps_max)
        rho, lam = cons.multipliers(y, q_scale)
        reason = "" if certified else (
            f"not certified: rdg {gap_rdg:.2e} (max {thr.rdg_max:g}), eps {eps:.2e}, "
            f"lambda_min(H) {min_eig:.2e}")
        return Certificate(certified, eps, min_eig, rho, lam, Hn * q_scale, lower_n * q_scale,
                           gap_rdg, method, cost_n * q_scale, reason)

    def _eps_sdp(self, Qn, x, MX) -> Optional[np.ndarray]:
        """min eps s.t. -eps <= H x <= eps, H >= 0 over (rho, lam) (paper 000 VII-C)."""
        cons = self.constraints
        n, m = cons.n, len(cons.mats)
        if self._svec_mats is None:
            self._svec_mats = np.stack([svec(M) for M in cons.mats], axis=1)
        ones = np.ones((n, 1))
        A = np.block([
            [-MX.T, -ones],
            [MX.T, -ones],
            [-self._svec_mats, np.zeros((self._svec_mats.shape[0], 1))],
        ])
        Qx = Qn @ x
        b = np.concatenate([Qx, -Qx, svec(Qn)])
        q = np.zeros(m + 1)
        q[-1] = 1.0
        cones = [clarabel.NonnegativeConeT(2 * n), clarabel.PSDTriangleConeT(n)]
        try:
            solver = clarabel.DefaultSolver(sp.csc_matrix((m + 1, m + 1)), q, sp.csc_matrix(A), b,
                                            cones, clarabel_settings(self.settings))
            sol = solver.solve()
        except BaseException as exc:  # noqa: BLE001 (Rust panics)
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise
            return None
        if status_name(sol.status, self.settings) not in ("optimal", "inaccurate"):
            return None
        y = np.asarray(sol.x, dtype=float)[:m]
        return y if np.all(np.isfinite(y)) else None


def certify(Q, A0, As, x_hat, settings: SdpSettings | None = None,
            thresholds: TightnessThresholds | None = None,
            x_norm_sq_bound: Optional[float] = None, use_sdp: bool = True) -> Certificate:
    """One-shot certificate of x_hat (see module docstring); builds a Certifier each call."""
    return Certifier(A0, As, thresholds, settings).certify(Q, x_hat, x_norm_sq_bound, use_sdp)
