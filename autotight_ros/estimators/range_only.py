"""Certified range-only localization of one position (paper 000 eq 26, lifting z (27) or y (28)).

Conditioning: ``problems.range_only.condition_ranges`` centres the anchors and scales by their RMS
spread s (the cost scales by s^-4; minimisers map one to one); the sdp layer divides Q by its
Frobenius norm. With range stds (``RangeMeasurements.sigmas``, from ``Range.variance`` or the node's
``range_sigma``) the cost is the weighted eq 26 (:func:`range_weights`) in the cost, the
certificate and the covariance (Lemma 1 of paper 001: (L^T H L)^-1). Without them it is eq 26
unweighted (as in the paper) and the covariance is scaled by the residual variance estimate
``f / (N - 3)`` (docs/core-sdp.md).
"""

from __future__ import annotations

import math
import time

import numpy as np

from autotight_ros.constraints.check import checked_constraints
from autotight_ros.constraints.factory import make_provider
from autotight_ros.constraints.providers import ConstraintProvider
from autotight_ros.estimators import ambiguity
from autotight_ros.estimators.batch import estimate_many
from autotight_ros.estimators.config import EstimatorConfig
from autotight_ros.estimators.core import SolverCore, run_guarded
from autotight_ros.estimators.range_fast import CompiledRangeFix
from autotight_ros.kernels.range_newton import information_z as _information_z
from autotight_ros.linalg import lapack
from autotight_ros.linalg.finite_diff import central_jacobian
from autotight_ros.local.q_solvers import levenberg_marquardt_range_q, range_x
from autotight_ros.local.range_gn import gauss_newton_range, linear_trilateration
from autotight_ros.problems.base import CostRoundoff
from autotight_ros.problems.range_only import (
    RangeConditioning,
    RangeOnlyLifter,
    range_cost,
    range_cost_roundoff,
    validate_ranges,
)
from autotight_ros.sdp.covariance import fim_covariance, information_is_definite
from autotight_ros.sdp.judge import weight_span_verdict
from autotight_ros.types import Estimate, InvalidMeasurement, RangeMeasurements, Status

DEFAULT_MIN_ANCHORS = 4
#: the Q-based linear trilateration is used when the anchor scatter (Q's theta block, 4 sum a a^T)
#: has lambda_min / lambda_max above this; else range_gn.linear_trilateration (coplanar anchors)
LINEAR_INIT_RCOND = 1e-9


class _RangeAdapter:
    """ProblemAdapter of core.py on the conditioned Q (5x5 for the z lifting: O(1) after Q)."""

    def __init__(self, lifter: RangeOnlyLifter, cm: RangeMeasurements, scale: float = 1.0):
        self.lifter, self.meas, self.scale = lifter, cm, float(scale)
        a = cm.anchors
        self._r2 = cm.ranges * cm.ranges
        self._anchor_norms = np.sqrt((a * a).sum(axis=1))
        self.weights = range_weights(cm)
        w = np.ones(len(a)) if self.weights is None else self.weights
        self.Q = (
            self._cost_matrix(a, self._r2, w)
            if lifter.lifting == "z"
            else lifter.get_Q(cm, weights=[w])
        )

    def _cost_matrix(self, a, r2, w) -> np.ndarray:
        """Q = R^T diag(w) R with rows [d_k^2 - |m_k|^2, 2 m_k, -1] (residual_rows, z)."""
        R = np.empty((len(a), 5))
        R[:, 0] = r2 - self._anchor_norms**2
        R[:, 1:4] = 2.0 * a
        R[:, 4] = -1.0
        return R.T @ (w[:, None] * R)

    def cost_roundoff(self) -> CostRoundoff:
        """Forward error of building :attr:`Q` from the conditioned data as stored
        (``problems.range_only.range_cost_roundoff``; docs/certificate-radius.md)."""
        return range_cost_roundoff(
            self.meas.anchors, self.meas.ranges, self.weights, self.lifter._norm_sq_coeffs()
        )

    def _initial_position(self):
        """Linear trilateration from Q: argmin over [theta, z] with z free (eliminating z is the
        centring of ``range_gn.linear_trilateration``); that function for coplanar anchors."""
        if self.lifter.lifting == "z":
            sol, ok = lapack.spd_solve(self.Q[1:, 1:], -self.Q[1:, 0])
            if ok and math.isfinite(float(sol.sum())):
                d = lapack.eigvalsh(self.Q[1:4, 1:4])
                if d[0] > LINEAR_INIT_RCOND * d[-1]:
                    return sol[:3]
        return linear_trilateration(self.meas)

    def local_solve(self, init):
        start = init if init is not None else self._initial_position()
        if self.lifter.lifting == "z":
            return levenberg_marquardt_range_q(self.Q, start)[0]
        return gauss_newton_range(self.meas, init=start, weights=self.weights).position

    def refine(self, theta):
        return self.local_solve(np.asarray(theta, dtype=float).reshape(-1))

    def lift(self, theta) -> np.ndarray:
        if self.lifter.lifting == "z":
            return range_x(np.asarray(theta, dtype=float).reshape(3))
        return self.lifter.lift(np.asarray(theta).reshape(1, -1))

    def theta_from_x(self, x):
        return self.lifter.theta_from_x(x).reshape(-1)

    def radius_units(self, lifted_radius: float, x) -> tuple[float, float]:
        """Lifted radius -> (metres, NaN): the position block of x is theta' = (theta - a_bar)/s
        (docs/certificate-radius.md, "Range-only")."""
        return self.scale * lifted_radius, float("nan")

    def x_norm_sq_bound(self, cost_upper: float) -> float:
        """f(theta) <= f_hat implies w_k (d_k^2 - |m_k - theta|^2)^2 <= f_hat for every k, so
        |theta| <= min_k |m_k| + sqrt(d_k^2 + sqrt(f_hat / w_k)); |x|^2 = 1 + |theta|^2 + |theta|^4
        for both liftings (|vech(theta theta^T)| = |theta|^2)."""
        w = np.ones(len(self._r2)) if self.weights is None else self.weights
        r = float(
            np.min(self._anchor_norms + np.sqrt(self._r2 + np.sqrt(max(cost_upper, 0.0) / w)))
        )
        return 1.0 + r**2 + r**4


def range_weights(cm: RangeMeasurements) -> np.ndarray | None:
    """Weights of the squared residuals r_k = d_k^2 - |m_k - theta|^2 from the range stds
    (weighted eq 26): var(r_k) ~ 4 d_k^2 sigma_k^2 to first order, so w_k = 1 / (4 sigma_k^2
    (d_k^2 + sigma_k^2)) (the sigma^2 term keeps w finite at d ~ 0). The weighted cost is then a
    chi-square value and is invariant under the conditioning (w' = s^4 w, r' = r / s^2).
    None (unweighted, as in the paper) when no sigmas are given."""
    if cm.sigmas is None:
        return None
    sig = np.asarray(cm.sigmas, dtype=float).reshape(-1)
    if sig.shape != cm.ranges.shape or not np.all(np.isfinite(sig)) or np.any(sig <= 0):
        raise InvalidMeasurement("range sigmas must be finite, > 0 and one per range")
    v = sig * sig
    return 1.0 / (4.0 * v * (cm.ranges * cm.ranges + v))


def published_cost(est: Estimate, meas: RangeMeasurements, thresholds) -> Estimate:
    """``est`` with its cost evaluated directly at the published position from the raw data
    (weighted eq 26, ``problems.range_only.range_cost``), not as x^T Q x of the conditioned Q:
    exact to ``gamma_(N+8) f + 2 sqrt(f e) + e`` with ``e = gamma_8^2 sum_k w_k (d_k^2 +
    |m_k - theta|^2)^2`` (docs/certificate-radius.md, "Published cost"); no certificate when
    the weights span more than ``thresholds.max_weight_span`` (``weight_span_verdict``)."""
    p = est.position
    if p is None or not np.all(np.isfinite(p)):
        return est
    w = range_weights(meas)
    est.cost = range_cost(meas, p, w)
    if w is not None and est.certified:
        span = float(np.max(w) / np.min(w)) if np.min(w) > 0 else math.inf
        weight_span_verdict(est, span, thresholds)
    return est


def _condition(meas: RangeMeasurements) -> tuple[RangeMeasurements, RangeConditioning]:
    """``problems.range_only.condition_ranges`` on validated data (no second validation)."""
    a = np.asarray(meas.anchors, dtype=float)
    abar = a.sum(axis=0) * (1.0 / len(a))
    ac = a - abar
    s = math.sqrt(float((ac * ac).sum()) / len(a))
    if not math.isfinite(s) or s < 1e-9:
        s = 1.0
    sig = None if meas.sigmas is None else np.asarray(meas.sigmas) / s
    cm = RangeMeasurements(
        anchors=ac / s, ranges=np.asarray(meas.ranges, dtype=float) / s, sigmas=sig, ids=meas.ids
    )
    return cm, RangeConditioning(abar=abar, scale=s)


class RangeOnlyEstimator:
    """``estimate(RangeMeasurements, init=None) -> Estimate`` (position in ``Estimate.position``)."""

    def __init__(
        self, config: EstimatorConfig | None = None, provider: ConstraintProvider | None = None
    ):
        self.config = config or EstimatorConfig(constraints="primary")
        self.lifter = RangeOnlyLifter(n_positions=1, lifting=self.config.range_lifting, d=3)
        self.provider = provider or make_provider(self.config, self.lifter)
        self._core = None
        if not self.provider.depends_on_parameters:
            self._core = SolverCore(
                self.lifter.get_A0(), checked_constraints(self.provider, self.lifter), self.config
            )
        self._fast = (
            CompiledRangeFix(
                self, LINEAR_INIT_RCOND, DEFAULT_MIN_ANCHORS, _RangeAdapter.radius_units
            )
            if CompiledRangeFix.applies(self)
            else None
        )

    @property
    def min_measurements(self) -> int:
        return self.config.min_measurements or DEFAULT_MIN_ANCHORS

    def estimate_many(self, measurements, inits=None, stamps=None) -> list[Estimate]:
        """One :meth:`estimate` per RangeMeasurements (``estimators.batch.estimate_many``)."""
        return estimate_many(self.estimate, measurements, inits, stamps)

    def estimate(self, meas: RangeMeasurements, init=None, stamp=None) -> Estimate:
        t_start = time.perf_counter()
        n = len(meas) if meas is not None else 0

        def solve() -> Estimate:
            if meas is None:
                raise InvalidMeasurement("no measurements")
            if self._fast is not None:  # compiled route; None: the general path decides
                est = self._fast.estimate(meas, init)
                if est is not None:
                    return published_cost(est, meas, self.config.thresholds)
            validate_ranges(meas, 3)
            if n < self.min_measurements:
                raise InvalidMeasurement(f"{n} anchors, need at least {self.min_measurements}")
            return published_cost(self._estimate(meas, init, t_start), meas, self.config.thresholds)

        return run_guarded(solve, self.config, n, stamp, t_start)

    def _estimate(self, meas, init, t_start) -> Estimate:
        t0 = time.perf_counter()
        cm, cond = _condition(meas)
        prob = _RangeAdapter(self.lifter, cm, cond.scale)
        core = self._core or SolverCore(
            self.lifter.get_A0(),
            checked_constraints(self.provider, self.lifter, {"anchors": meas.anchors}),
            self.config,
        )
        timings = {"condition": (time.perf_counter() - t0) * 1e3}
        init_c = cond.to_conditioned(np.asarray(init, dtype=float)) if init is not None else None
        res = core.run(prob, init_c, t_start)
        timings.update(res.timings)
        if res.status == Status.SOLVER_ERROR or res.theta is None:
            return Estimate(
                status=Status.SOLVER_ERROR, reason=res.reason, method=res.method, timings=timings
            )
        weighted = prob.weights is not None
        est = self.result_estimate(res, cond, weighted, timings)
        if res.H is not None:
            est.covariance = self._covariance(res, prob, cond, len(meas))
        if est.ok:
            theta_c = np.asarray(res.theta, dtype=float).reshape(3)
            found = ambiguity.range_mirror(
                prob, theta_c, res.cost, len(meas), weighted, cond.scale, self.config.thresholds
            )
            self.check_unique(est, found, cond, len(meas))
        return est

    @staticmethod
    def result_estimate(res, cond: RangeConditioning, weighted: bool, timings) -> Estimate:
        """The Estimate of a core result in original units (before covariance and uniqueness)."""
        # original cost = s^4 x conditioned cost (unweighted eq 26); weighted: invariant
        s4 = 1.0 if weighted else cond.scale**4
        position = cond.to_original(res.theta)
        return Estimate(
            status=res.status,
            certified=res.certified,
            method=res.method,
            position=position,
            svr=res.svr,
            rdg=res.rdg,
            cost=res.cost * s4,
            dual_cost=res.dual_cost * s4,
            reason=res.reason,
            timings=timings,
            radius_pos_m=res.radius_pos_m,
            radius_rot_deg=res.radius_rot_deg,
        )

    def check_unique(self, est, found, cond, n) -> None:
        """Not certified (reason names the ambiguity, covariance widened to cover both fixes)
        when fewer than 4 ranges or a mirror twin fits as well (``found``: the result of
        ``ambiguity.range_mirror`` / ``mirror_verdict``)."""
        thr = self.config.thresholds
        why = ""
        if found is not None:
            twin = cond.to_original(found[0])
            why = (
                f"mirror ambiguity: positions {np.round(est.position, 3).tolist()} and "
                f"{np.round(twin, 3).tolist()} (mirror through the anchors' plane) fit the "
                f"ranges within delta chi2 {found[1]:.3g} <= {thr.ambiguity_chi2:g}"
            )
            d = twin - est.position
            est.covariance = (
                est.covariance if est.covariance is not None else np.zeros((3, 3))
            ) + 0.25 * np.outer(d, d)
        if n < DEFAULT_MIN_ANCHORS:
            why = f"only {n} ranges: a unique 3-D fix needs at least {DEFAULT_MIN_ANCHORS}" + (
                f"; {why}" if why else ""
            )
        if why:
            est.status, est.certified = Status.NOT_CERTIFIED, False
            est.reason = f"{why}; {est.reason}" if est.reason else why

    def _covariance(self, res, prob, cond, n) -> np.ndarray | None:
        """(L^T H L)^-1 with L = dx/dtheta (paper 001 Lemma 1); with range sigmas the cost is the
        weighted eq 26 and this is the covariance itself, without them it is scaled by the
        residual variance sigma^2 = f/(N-3) of the unweighted eq 26, and mapped back through theta = s theta' + a_bar."""
        th = np.asarray(res.theta, dtype=float).reshape(-1)
        if self.lifter.lifting == "z":  # compiled; the y lifting through fim_covariance
            ev, cov_c = _information_z(np.ascontiguousarray(res.H, dtype=float), th)
            return self.information_covariance(ev, cov_c, res, prob.weights is not None, cond, n)
        L = np.zeros((self.lifter.dim, 3))
        sl = self.lifter.var_slices()
        L[sl["x_0"], :] = np.eye(3)
        sub = sl[f"{self.lifter.lifting}_0"]
        if self.lifter.lifting == "z":
            L[sub, :] = 2.0 * th
        else:
            L[sub, :] = central_jacobian(self.lifter.substitution, th, 1e-7)
        try:
            cov_c = fim_covariance(res.H, L)
        except ValueError:
            return None
        return self._scaled_covariance(cov_c, res, prob.weights is not None, cond, n)

    @classmethod
    def information_covariance(cls, ev, cov_c, res, weighted, cond, n) -> np.ndarray | None:
        """Covariance from the compiled (eigenvalues, inverse) of the z-lifted information
        (``kernels.range_newton.information_z``): the test of ``fim_covariance``
        (``information_is_definite``) on those eigenvalues, then :meth:`_scaled_covariance`."""
        if not information_is_definite(float(ev[0]), float(ev[-1]), bool(np.isfinite(ev).all())):
            return None
        return cls._scaled_covariance(cov_c, res, weighted, cond, n)

    @staticmethod
    def _scaled_covariance(cov_c, res, weighted, cond, n) -> np.ndarray:
        """Conditioned covariance in original units (s^2): as is for the weighted eq 26 (H is the
        Fisher information itself), else times sigma^2 = f / (N - 3)."""
        if weighted:
            return cov_c * cond.scale**2
        sigma2 = res.cost / max(n - 3, 1)
        return cov_c * sigma2 * cond.scale**2 if sigma2 > 0 else cov_c * cond.scale**2
