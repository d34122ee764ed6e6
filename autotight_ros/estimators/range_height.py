"""Certified range-only fix with a declared tag height (paper 000 eqs 26-27 in d = 2).

A ground robot carries its UWB tag at a known height ``z0`` (std ``sigma_h``). With z fixed, the
range to anchor ``a_k`` constrains only the horizontal position p through the horizontal range
``rho_k^2 = r_k^2 - (z0 - a_kz)^2``: the squared residual of eq 26,
``r_k^2 - |a_k - (p, z0)|^2 = rho_k^2 - |m_k - p|^2`` (``m_k`` the anchor's horizontal
position), is exactly the d = 2 residual of eq 26, so the problem is the d = 2 range-only QCQP
(lifting ``x = [h, p, |p|^2]``, eq 27, one primary constraint ``h z = |p|^2``), solved and
certified by the package's ``SolverCore`` (local solve + certificate, SDP fallback) like d = 3.
``rho_k^2`` may be negative (a range shorter than the vertical offset): the squared form needs
no square root.

Weights (first order, independent per range): ``var(r_k^2 - dz_k^2) = 4 r_k^2 sigma_k^2 +
4 dz_k^2 sigma_h^2``, i.e. ``sigma_rho_k^2 = (r_k / rho_k)^2 sigma_k^2 + (dz_k / rho_k)^2
sigma_h^2``, ``w_k = 1 / (4 (r_k^2 + sigma_k^2) sigma_k^2 + 4 dz_k^2 sigma_h^2)``. The height
error is common to every range (correlated); the independent form ignores that correlation in
the weights, and the covariance below carries it exactly to first order.

No mirror rule: in d = 3 the twin is the reflection through the anchors' plane, i.e. the other
height; with z fixed it does not exist. The d = 2 analogue (anchors collinear in the horizontal
plane, the twin reflected through their line) is checked (:func:`line_twin`).

Covariance (first order, the estimator p(r, z0)): ``C_p = G S_r G^T + g g^T sigma_h^2``,
``G = (J^T W J)^-1 J^T W`` (J the horizontal Jacobian of the 3-D ranges at (p, z0),
W = diag(1 / sigma_k^2)), ``g = -G j_z`` (j_z the z column); ``var z = sigma_h^2``,
``cov(p, z) = g sigma_h^2``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from autotight_ros.constraints.check import checked_constraints
from autotight_ros.constraints.factory import make_provider
from autotight_ros.estimators.config import EstimatorConfig
from autotight_ros.estimators.consistency import (
    add_note,
    apply_test,
    chi2_bound,
    leave_one_out,
    note_leave_one_out,
)
from autotight_ros.estimators.core import LocalStep, SolverCore, run_guarded
from autotight_ros.estimators.range import RangeLocalizer
from autotight_ros.estimators.range_only import RangeOnlyEstimator
from autotight_ros.kernels.range_consensus import levenberg_marquardt
from autotight_ros.local.q_solvers import levenberg_marquardt_range_q
from autotight_ros.problems.base import CostRoundoff
from autotight_ros.problems.range_only import (
    RangeConditioning,
    RangeOnlyLifter,
    range_cost_roundoff,
)
from autotight_ros.types import Estimate, InvalidMeasurement, RangeMeasurements, Status

#: a d = 2 fix needs three ranges (two unknowns, one chi-square dof)
MIN_RANGES = 3


@dataclass(frozen=True)
class TagHeight:
    """A declared tag height [m, map frame] and its std [m]."""

    z_m: float
    sigma_m: float

    def __post_init__(self) -> None:
        if not math.isfinite(self.z_m) or abs(self.z_m) > 1e4:
            raise ValueError(f"tag height must be finite (|z| <= 1e4 m), got {self.z_m}")
        if not (math.isfinite(self.sigma_m) and 0.0 < self.sigma_m <= 10.0):
            raise ValueError(f"tag height sigma must lie in (0, 10] m, got {self.sigma_m}")


def horizontal_weights(ranges, sigmas, dz, sigma_h: float) -> np.ndarray:
    """w_k of the squared horizontal residual (module docstring, first order)."""
    r, s = np.asarray(ranges, float), np.asarray(sigmas, float)
    v = s * s
    return 1.0 / (4.0 * (r * r + v) * v + 4.0 * np.asarray(dz, float) ** 2 * sigma_h**2)


def effective_sigmas(ranges, sigmas, dz, sigma_h: float) -> np.ndarray:
    """Std of the range residual at (p, z0): sigma_k^2 + (dz_k / r_k)^2 sigma_h^2 (first order
    in the height error, dr/dz0 = dz / r)."""
    r, s = np.asarray(ranges, float), np.asarray(sigmas, float)
    return np.sqrt(s * s + (np.asarray(dz, float) / np.maximum(r, 1e-9)) ** 2 * sigma_h**2)


def _lift(p: np.ndarray) -> np.ndarray:
    return np.array([1.0, p[0], p[1], p[0] * p[0] + p[1] * p[1]])


def newton_2d(Q: np.ndarray, start: np.ndarray) -> np.ndarray:
    """The local solve of the d = 2 problem: the range-only Newton / Levenberg-Marquardt of
    d = 3 (``local.q_solvers.levenberg_marquardt_range_q``) on theta = p (2,)."""
    return levenberg_marquardt_range_q(Q, np.asarray(start, float).reshape(2))[0]


class _HeightAdapter:
    """ProblemAdapter of ``estimators.core`` for the conditioned d = 2 problem (4 x 4 Q)."""

    def __init__(self, lifter: RangeOnlyLifter, m: np.ndarray, rho2: np.ndarray, w, bound_r):
        self.lifter, self.m, self.rho2, self.w, self.bound_r = lifter, m, rho2, w, bound_r
        R = np.empty((len(m), 4))
        R[:, 0] = rho2 - np.sum(m * m, axis=1)
        R[:, 1:3] = 2.0 * m
        R[:, 3] = -1.0
        self.Q = R.T @ (w[:, None] * R)
        self.Q = 0.5 * (self.Q + self.Q.T)

    def start(self) -> np.ndarray:
        """Linear trilateration: argmin over [p, z] with z = |p|^2 free."""
        sol = np.linalg.lstsq(self.Q[1:, 1:], -self.Q[1:, 0], rcond=None)[0]
        return sol[:2]

    def local_step(self, init) -> LocalStep:
        p = newton_2d(self.Q, self.start() if init is None else np.asarray(init, float))
        return LocalStep(p, _lift(p))

    def refine(self, theta):
        return newton_2d(self.Q, np.asarray(theta, float).reshape(2))

    def lift(self, theta) -> np.ndarray:
        return _lift(np.asarray(theta, float).reshape(2))

    def theta_from_x(self, x):
        return self.lifter.theta_from_x(x).reshape(-1)

    def radius_units(self, lifted_radius: float, x) -> tuple[float, float]:
        return self.scale * lifted_radius, float("nan")

    scale = 1.0

    def x_norm_sq_bound(self, cost_upper: float) -> float:
        """f(p) <= f_hat implies |m_k - p|^2 <= rho_k^2 + sqrt(f_hat / w_k) for every k, so
        |p| <= min_k |m_k| + sqrt(max(rho_k^2 + sqrt(f_hat / w_k), 0)); |x|^2 = 1 + |p|^2 +
        |p|^4."""
        t = np.sqrt(np.maximum(self.rho2 + np.sqrt(max(cost_upper, 0.0) / self.w), 0.0))
        r = float(np.min(np.sqrt(np.sum(self.m * self.m, axis=1)) + t))
        return 1.0 + r**2 + r**4

    def cost_roundoff(self) -> CostRoundoff:
        """``range_cost_roundoff`` with |rho_k^2| <= r_k^2 + dz_k^2 (``bound_r``^2) in place of
        d_k^2: a bound on each stored entry, as that function needs."""
        return range_cost_roundoff(self.m, self.bound_r, self.w, np.ones(1))


@dataclass(frozen=True)
class _HeightConditioning(RangeConditioning):
    """``RangeConditioning`` of the d = 2 problem: p = scale p' + abar (2-D), z = z0."""

    z0: float = 0.0

    def to_original(self, position) -> np.ndarray:
        p = self.scale * np.asarray(position, float).reshape(2) + self.abar
        return np.array([p[0], p[1], self.z0])


def line_twin(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    """p reflected through the principal line of the horizontal anchors m (the d = 2 mirror):
    the line through their centroid along the major eigenvector of their 2 x 2 scatter (closed
    form; its normal is the minor eigenvector)."""
    m = np.asarray(m, float)
    c = m.mean(axis=0)
    d = m - c
    sxx, syy, sxy = float(d[:, 0] @ d[:, 0]), float(d[:, 1] @ d[:, 1]), float(d[:, 0] @ d[:, 1])
    lam = 0.5 * (sxx + syy) - math.hypot(0.5 * (sxx - syy), sxy)  # minor eigenvalue
    n = (
        np.array([sxy, lam - sxx])
        if abs(sxy) > 1e-300
        else np.array([1.0, 0.0] if sxx <= syy else [0.0, 1.0])
    )
    if abs(sxy) > 1e-300 and abs(lam - sxx) < abs(lam - syy):
        n = np.array([lam - syy, sxy])
    n = n / max(float(np.linalg.norm(n)), 1e-300)
    q = np.asarray(p, float).reshape(2)
    return q - 2.0 * float((q - c) @ n) * n


class HeightRangeEstimator:
    """``estimate(RangeMeasurements) -> Estimate`` of the d = 2 problem (module docstring); the
    published position is (p, z0), its 3 x 3 covariance the first-order one. Needs sigmas."""

    def __init__(self, height: TagHeight, config: EstimatorConfig | None = None):
        self.height = height
        self.config = config or EstimatorConfig(constraints="primary")
        self.lifter = RangeOnlyLifter(n_positions=1, lifting="z", d=2)
        # one position's lifting [h, p, |p|^2] has one quadratic relation, h z = |p|^2: the
        # primary constraint is the whole learned set (as the shipped d = 3 one-position set)
        provider = make_provider(
            dataclasses.replace(self.config, constraints="primary"), self.lifter
        )
        self.core = SolverCore(
            self.lifter.get_A0(), checked_constraints(provider, self.lifter), self.config
        )

    @property
    def min_measurements(self) -> int:
        return max(self.config.min_measurements or MIN_RANGES, MIN_RANGES)

    def estimate(self, meas: RangeMeasurements, init=None, stamp=None) -> Estimate:
        t_start = time.perf_counter()
        n = len(meas) if meas is not None else 0
        return run_guarded(lambda: self._estimate(meas, t_start), self.config, n, stamp, t_start)

    def _estimate(self, meas: RangeMeasurements, t_start: float) -> Estimate:
        if meas is None or meas.sigmas is None:
            raise InvalidMeasurement("a declared tag height needs range sigmas")
        a = np.asarray(meas.anchors, float).reshape(-1, 3)
        r = np.asarray(meas.ranges, float).reshape(-1)
        sig = np.asarray(meas.sigmas, float).reshape(-1)
        if not (len(a) == len(r) == len(sig)) or len(r) < self.min_measurements:
            raise InvalidMeasurement(f"{len(r)} ranges, need {self.min_measurements}")
        if not (np.isfinite(a).all() and np.isfinite(r).all() and np.all(r >= 0)):
            raise InvalidMeasurement("anchors and ranges must be finite, ranges >= 0")
        if not (np.isfinite(sig).all() and np.all(sig > 0)):
            raise InvalidMeasurement("range sigmas must be finite and > 0")
        z0, sh = self.height.z_m, self.height.sigma_m
        dz = z0 - a[:, 2]
        # conditioning: centre the horizontal anchors, scale by their RMS spread
        c = a[:, :2].mean(axis=0)
        s = math.sqrt(float(np.mean(np.sum((a[:, :2] - c) ** 2, axis=1))))
        if not math.isfinite(s) or s < 1e-9:
            raise InvalidMeasurement("the anchors coincide horizontally: no horizontal fix")
        m = (a[:, :2] - c) / s
        rho2 = (r * r - dz * dz) / (s * s)
        w = horizontal_weights(r / s, sig / s, dz / s, sh / s)
        prob = _HeightAdapter(self.lifter, m, rho2, w, np.sqrt(r * r + dz * dz) / s)
        prob.scale = s
        res = self.core.run(prob, None, t_start)
        if res.status == Status.SOLVER_ERROR or res.theta is None:
            return Estimate(status=Status.SOLVER_ERROR, reason=res.reason, method=res.method)
        pc = np.asarray(res.theta, float).reshape(2)
        est = RangeOnlyEstimator.result_estimate(
            res, _HeightConditioning(abar=c, scale=s, z0=z0), True, dict(res.timings)
        )
        pos = np.asarray(est.position, float)
        est.covariance = height_covariance(a, sig, pos, sh)
        add_note(est, f"tag height declared: z = {z0:g} m (sigma {sh:g} m), d = 2 fix")
        if est.ok:
            self._check_twin(est, prob, pc, float(res.cost), s, c, z0)
        return est

    def _check_twin(self, est, prob, pc, cost, s, c, z0) -> None:
        """Not certified when the line-mirror twin (collinear horizontal anchors) is a distinct
        local minimum within ``ambiguity_chi2`` of the cost (the weighted cost is a chi-square)."""
        thr = self.config.thresholds
        twin = prob.refine(line_twin(prob.m, pc))
        xt = _lift(twin)
        d_m = s * float(np.linalg.norm(twin - pc))
        if not d_m > max(thr.radius_pos_max_m, 1e-6):
            return
        delta = float(xt @ prob.Q @ xt) - cost
        if delta <= thr.ambiguity_chi2:
            t3 = [s * twin[0] + c[0], s * twin[1] + c[1], z0]
            est.status, est.certified = Status.NOT_CERTIFIED, False
            add_note(
                est,
                f"line ambiguity: {np.round(t3, 3).tolist()} (mirror through the anchors' "
                f"horizontal line) fits within delta chi2 {delta:.3g} <= {thr.ambiguity_chi2:g}",
            )


def height_covariance(anchors, sigmas, position, sigma_h: float) -> np.ndarray | None:
    """First-order 3 x 3 covariance of (p, z0) (module docstring); None when J^T W J is not
    positive definite (the horizontal position is not determined)."""
    a = np.asarray(anchors, float).reshape(-1, 3)
    x = np.asarray(position, float).reshape(1, 3)
    d = np.linalg.norm(x - a, axis=1, keepdims=True)
    if not np.all(d > 0):
        return None
    J3 = (x - a) / d
    Wv = 1.0 / np.asarray(sigmas, float).reshape(-1) ** 2
    J = J3[:, :2]
    info = (J * Wv[:, None]).T @ J
    ev = np.linalg.eigvalsh(info)
    if not ev[0] > 1e-12 * max(ev[1], 1e-300):
        return None
    Ci = np.linalg.inv(info)
    g = -Ci @ (J * Wv[:, None]).T @ J3[:, 2]
    C = np.zeros((3, 3))
    C[:2, :2] = Ci + np.outer(g, g) * sigma_h**2
    C[:2, 2] = C[2, :2] = g * sigma_h**2
    C[2, 2] = sigma_h**2
    return 0.5 * (C + C.T)


def fit_horizontal(anchors, ranges, sigmas, z0: float, start, iterations: int = 20):
    """Levenberg-Marquardt of ``sum_k ((r_k - |a_k - (p, z0)|) / sigma_k)^2`` over p from
    ``start`` (the consensus fit ``kernels.range_consensus.levenberg_marquardt`` in d = 2, z
    held at z0); returns (position (3,), chi2)."""
    a, r, s = (np.ascontiguousarray(v, dtype=np.float64) for v in (anchors, ranges, sigmas))
    x0 = np.empty(3)
    x0[:2] = np.asarray(start, float).reshape(-1)[:2]
    x0[2] = float(z0)
    x, chi2 = levenberg_marquardt(a, r, 1.0 / (s * s), x0, int(iterations), 2)
    return x, float(chi2)


def check_height_fix(est: Estimate, meas: RangeMeasurements, sigma_h: float, level: float):
    """Chi-square test of a height fix on N - 2 dof with the effective sigmas
    (:func:`effective_sigmas`), then the leave-one-out test in d = 2
    (``consistency.leave_one_out``: each range against the fit of the others, linearised at the
    fix, needs >= 3 others, Bonferroni over the N ranges)."""
    if not est.ok or est.position is None or meas.sigmas is None:
        return est
    a = np.asarray(meas.anchors, float)
    r = np.asarray(meas.ranges, float)
    x = np.asarray(est.position, float)
    se = effective_sigmas(r, meas.sigmas, x[2] - a[:, 2], sigma_h)
    e = (r - np.linalg.norm(x[None] - a, axis=1)) / se
    apply_test(est, float(e @ e), len(r) - 2, level)
    if est.consistent:
        fail = leave_one_out(a, r, se, x, level, dim=2)
        if fail is not None:
            note_leave_one_out(est, fail, meas.ids, level, len(r), ", declared tag height")
    return est


def height_ambiguity(anchors, ranges, sigmas, position, unique_m: float, level: float):
    """(k, x2) when the ranges without range k are consistent (chi-square at ``level``) with a
    position x2 more than ``unique_m`` from the fix, fitted from the fix and from its reflection
    through the principal horizontal line of those anchors (the d = 2 twin): the fix has a second
    explanation, e.g. one NLOS range that picks the side of near-collinear anchors; None when
    every subset agrees (needs >= 4 ranges: 3 remain, 1 dof)."""
    a, r, s = (np.asarray(v, float) for v in (anchors, ranges, sigmas))
    x = np.asarray(position, float).reshape(3)
    n = len(r)
    if n < 4:
        return None
    bound = chi2_bound(n - 1 - 2, level)
    for k in range(n):
        keep = np.arange(n) != k
        twin = line_twin(a[keep, :2], x[:2])
        for start in (x[:2], twin):
            x2, chi2 = fit_horizontal(a[keep], r[keep], s[keep], x[2], start)
            if chi2 <= bound and float(np.linalg.norm(x2 - x)) > unique_m:
                return k, x2
    return None


def leave_one_out_shift_height(anchors, ranges, sigmas, position, nlos_only: bool = True):
    """(largest horizontal shift [m] of the fix when one range is left out, k) for a height fix
    (``range_robust.leave_one_out_shift`` in d = 2); needs >= 4 ranges, else (inf, -1)."""
    a, r, s = (np.asarray(v, float) for v in (anchors, ranges, sigmas))
    x = np.asarray(position, float).reshape(3)
    n = len(r)
    if n < 4:
        return math.inf, -1
    best, kb = 0.0, -1
    for k in range(n):
        keep = np.arange(n) != k
        xk, _ = fit_horizontal(a[keep], r[keep], s[keep], x[2], x)
        if nlos_only and not r[k] > float(np.linalg.norm(xk - a[k])):
            continue
        dk = float(np.linalg.norm(xk - x))
        if not math.isfinite(dk):
            return math.inf, k
        if dk > best:
            best, kb = dk, k
    return best, kb


class HeightRangeLocalizer(RangeLocalizer):
    """:class:`~autotight_ros.estimators.range.RangeLocalizer` with a declared tag height: the
    d = 2 certified fix and its consistency test (:func:`check_height_fix`)."""

    def __init__(self, anchor_map, height: TagHeight, config: EstimatorConfig | None = None):
        config = config or EstimatorConfig(constraints="primary")
        super().__init__(anchor_map, config, HeightRangeEstimator(height, config))  # type: ignore[arg-type]
        self.height = height

    def check(self, est: Estimate, meas: RangeMeasurements) -> None:
        check_height_fix(est, meas, self.height.sigma_m, self.config.consistency_level)
