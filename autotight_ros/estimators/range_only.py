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

import functools
import math
import time

import numpy as np

from autotight_ros.constraints.check import checked_constraints
from autotight_ros.constraints.factory import make_provider
from autotight_ros.constraints.providers import ConstraintProvider
from autotight_ros.estimators import ambiguity
from autotight_ros.estimators.batch import estimate_many
from autotight_ros.estimators.config import EstimatorConfig
from autotight_ros.estimators.core import LocalStep, SolverCore, run_guarded
from autotight_ros.kernels import certificate as _kc
from autotight_ros.kernels import roundoff as _kro
from autotight_ros.kernels.range_certificate import certified_fix
from autotight_ros.kernels.range_newton import information_z as _information_z
from autotight_ros.linalg import lapack
from autotight_ros.linalg.finite_diff import central_jacobian
from autotight_ros.local import q_solvers
from autotight_ros.local.q_solvers import levenberg_marquardt_range_q, range_x
from autotight_ros.local.range_gn import gauss_newton_range, linear_trilateration
from autotight_ros.problems.base import CostRoundoff, gamma
from autotight_ros.problems.range_only import (
    RangeConditioning,
    RangeOnlyLifter,
    range_cost,
    range_cost_roundoff,
    validate_ranges,
)
from autotight_ros.sdp import radius
from autotight_ros.sdp.candidates import QR_MIN_RATIO, Evaluated
from autotight_ros.sdp.covariance import fim_covariance, information_is_definite
from autotight_ros.sdp.judge import Certificate, h_scale, judgement, weight_span_verdict
from autotight_ros.types import (
    CertificateMethod,
    Estimate,
    InvalidMeasurement,
    RangeMeasurements,
    Status,
    Strategy,
)

DEFAULT_MIN_ANCHORS = 4
#: the Q-based linear trilateration is used when the anchor scatter (Q's theta block, 4 sum a a^T)
#: has lambda_min / lambda_max above this; else range_gn.linear_trilateration (coplanar anchors)
LINEAR_INIT_RCOND = 1e-9
#: the compiled min-norm multipliers are used only when the last pivot of the QR is this many
#: times above the strictest cut-off of ``LocalMultipliers.min_norm_multipliers`` (QR_MIN_RATIO;
#: the rank cut-offs are smaller): the certifier then takes the same full-rank QR branch, whose
#: solution is unique, so both differ by round-off only; else the certifier computes them
RANK_MARGIN = 100.0
_EMPTY = np.zeros(0)


class _RangeStepKernel:
    """The constant arguments of ``kernels.range_certificate.certified_fix`` for one
    ``SolverCore`` (z lifting, no certificate frame, no redundancy) and one fix's arrays."""

    __slots__ = ("core", "args", "norm0", "rank_min", "fused")

    def __init__(self, core: SolverCore):
        self.core = core
        #: the min-norm candidate judged and published here when certified (the general route,
        #: ``Certifier.certify``, only otherwise); False: always the general route
        self.fused = True
        judge = core.certifier.judge
        self.norm0 = float(judge.constraints.norms[0])
        self.args = (
            judge.mats_rows,
            judge.mats_flat,
            float(judge.h_target),
            self.norm0,
            int(judge.h_index),
            float(LINEAR_INIT_RCOND),
            q_solvers.RANGE_MAX_ITER,
            q_solvers.RANGE_TOL,
            q_solvers.LM_INITIAL_DAMPING,
            q_solvers.NEWTON_STOP,
            q_solvers.STEP_FLOOR,
            q_solvers.MAX_BACKTRACK,
            radius.ROUNDOFF_TOL,
        )
        self.rank_min = RANK_MARGIN * QR_MIN_RATIO

    @staticmethod
    def applies(core: SolverCore | None, lifting: str) -> bool:
        """z lifting and a fixed constraint set of the primary form (5 x 5, at most 5
        constraints, no frame, no redundancy): what ``certified_fix`` is written for."""
        if core is None or lifting != "z":
            return False
        cert = core.certifier
        return (
            cert.frame_source is None
            and not cert.has_redundancy
            and cert.constraints.n == 5
            and len(cert.constraints.mats) <= 5
        )

    @staticmethod
    def arrays(meas: RangeMeasurements) -> tuple | None:
        """Contiguous float (anchors, ranges, sigmas) of one fix; None when their shapes do not
        fit (the Python validation then reports it)."""
        try:
            a = np.ascontiguousarray(meas.anchors, dtype=np.float64)
            r = np.ascontiguousarray(meas.ranges, dtype=np.float64)
            sig = (
                _EMPTY
                if meas.sigmas is None
                else np.ascontiguousarray(meas.sigmas, dtype=np.float64)
            )
        except (TypeError, ValueError):
            return None
        n = r.shape[0] if r.ndim == 1 else -1
        if a.ndim != 2 or a.shape != (n, 3) or (meas.sigmas is not None and sig.shape != (n,)):
            return None
        return a, r, sig


class _RangeAdapter:
    """ProblemAdapter of core.py on the conditioned Q (5x5 for the z lifting: O(1) after Q).

    With ``step`` (z lifting, a fixed constraint set without redundancy or frame)
    :meth:`local_step` is one compiled call (``kernels.range_certificate.certified_fix``:
    conditioning, Q, start, local solve, the min-norm candidate, radius, covariance
    information, mirror twin); the Python conditioning (``cm``) is then built only where a later
    stage needs it. ``raw``: the measurements and start in original units."""

    def __init__(
        self,
        lifter: RangeOnlyLifter,
        cm: RangeMeasurements | None,
        scale: float = 1.0,
        raw: RangeMeasurements | None = None,
        step: _RangeStepKernel | None = None,
        step_arrays: tuple | None = None,
        init_raw: np.ndarray | None = None,
    ):
        self.lifter, self.scale, self.raw, self.init_raw = lifter, float(scale), raw, init_raw
        self.step = step if step_arrays is not None else None
        self.step_arrays = step_arrays
        self.cond: RangeConditioning | None = None
        self.step_out: tuple | None = None  # the compiled step's by-products (module docstring)
        self.step_cert: Certificate | None = None  # its certificate when judged certified here
        self._Q: np.ndarray | None = None
        self._cm: RangeMeasurements | None = None
        if cm is not None:
            self._set_meas(cm)

    def _set_meas(self, cm: RangeMeasurements) -> None:
        self._cm = cm
        a = cm.anchors
        self._r2 = cm.ranges * cm.ranges
        self._anchor_norms = np.sqrt((a * a).sum(axis=1))
        self._weights = range_weights(cm)

    @property
    def weights(self) -> np.ndarray | None:
        """Weights of the conditioned squared residuals (``range_weights``; None: unweighted)."""
        _ = self.meas
        return self._weights

    @property
    def meas(self) -> RangeMeasurements:
        """The conditioned measurements (built from ``raw`` on first use)."""
        if self._cm is None:
            if self.raw is None:
                raise RuntimeError("range adapter without measurements")
            cm, cond = _condition(self.raw)
            if self.cond is None:
                self.cond, self.scale = cond, cond.scale
            self._set_meas(cm)
        assert self._cm is not None
        return self._cm

    @property
    def Q(self) -> np.ndarray:
        if self._Q is None:
            cm = self.meas
            w = np.ones(len(cm.anchors)) if self.weights is None else self.weights
            self._Q = (
                self._cost_matrix(cm.anchors, self._r2, w)
                if self.lifter.lifting == "z"
                else self.lifter.get_Q(cm, weights=[w])
            )
        return self._Q

    def _cost_matrix(self, a, r2, w) -> np.ndarray:
        """Q = R^T diag(w) R with rows [d_k^2 - |m_k|^2, 2 m_k, -1] (residual_rows, z)."""
        R = np.empty((len(a), 5))
        R[:, 0] = r2 - self._anchor_norms**2
        R[:, 1:4] = 2.0 * a
        R[:, 4] = -1.0
        return R.T @ (w[:, None] * R)

    def cost_roundoff(self) -> CostRoundoff:
        """Forward error of building :attr:`Q` from the conditioned data as stored
        (``problems.range_only.range_cost_roundoff``; docs/certificate-radius.md); for the Q
        of the compiled step, :func:`compiled_cost_roundoff` of its raw data."""
        if self.step_out is not None and self.step_arrays is not None:
            # sigma of ``compiled_cost_roundoff``, computed in the compiled step's own call
            return step_cost_roundoff(self._step_sigma, len(self.step_arrays[1]))
        return range_cost_roundoff(
            self.meas.anchors, self.meas.ranges, self.weights, self.lifter._norm_sq_coeffs()
        )

    def _initial_position(self):
        """Linear trilateration from Q: argmin over [theta, z] with z free (eliminating z is the
        centring of ``range_gn.linear_trilateration``); that function for coplanar anchors."""
        if self.lifter.lifting == "z":  # (the same test as in the compiled step)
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

    def local_step(self, init) -> LocalStep:
        """The local solution from ``init`` (original units; None: from Q) and its lift; with
        ``step`` in one compiled call that also evaluates its min-norm certificate."""
        if self.step is not None and self.raw is not None:
            evaluated = self._compiled_step()
            if evaluated is not None and self.step_out is not None:
                theta, x = self.step_out[0], self._step_x
                if evaluated and evaluated[0] is None:
                    return LocalStep(theta, x, None, self.step_cert)
                return LocalStep(theta, x, evaluated[0] if evaluated else None)
            validate_ranges(self.raw, 3)  # its error, else the start from linear trilateration
        _ = self.meas  # the Python conditioning (sets ``cond``)
        assert self.cond is not None
        init_c = None if init is None else self.cond.to_conditioned(np.asarray(init, dtype=float))
        theta = self.local_solve(init_c)
        return LocalStep(theta, self.lift(theta))

    def _compiled_step(self) -> list | None:
        """``certified_fix`` on ``raw``: None where its numbers do not exist; else sets the
        conditioning, Q and ``step_out`` and returns [Evaluated] (the min-norm candidate, where
        its QR is clearly full rank) or []."""
        assert self.step is not None and self.raw is not None and self.step_arrays is not None
        k, (a, r, sig) = self.step, self.step_arrays
        out = certified_fix(
            a,
            r,
            sig,
            self.raw.sigmas is not None,
            _EMPTY if self.init_raw is None else self.init_raw,
            self.init_raw is not None,
            *k.args,
        )
        (ok, abar, s, theta, x, q_scale, cost_n, max_viol, d, y, Hn, eps, ev, round_off) = out[:14]
        B, rad, info_ev, cov_c, twin, twin_cost, q_norm, Q, Qn, Qnx, MX, sigma = out[14:]
        if not ok:
            return None
        self.cond, self.scale, self._Q = RangeConditioning(abar=abar, scale=s), s, Q
        self.step_out = (theta, info_ev, cov_c, twin, twin_cost, q_norm)
        self._step_x, self._step_sigma = x, float(sigma)
        if not (d[-1] > k.rank_min * d[0]):
            return []  # the min-norm multipliers are computed by the certifier (rank cut-offs)
        if k.fused and self._step_certificate(q_scale, cost_n, max_viol, y, Hn, eps, ev, out):
            return [None]  # certified here (``step_cert``): the certifier is not asked
        rows = np.array([[0.0, ev[0], ev[1], eps, y[0] / k.norm0, round_off]])
        return [
            Evaluated(
                k.core.certifier.judge,
                q_scale,
                Qn,
                Qnx,
                cost_n,
                MX,
                max_viol,
                B,
                rows,
                y[None, :],
                Hn[None, :, :],
                "local",
                lifted=rad,
            )
        ]

    def _step_certificate(self, q_scale, cost_n, max_viol, y, Hn, eps, ev, out) -> bool:
        """Judge the compiled step's min-norm candidate as ``Certifier.certify`` would (its only
        source here: no frame, no redundancy, no given multipliers) and, when the judge's rule
        certifies it, keep its :class:`Certificate` in ``step_cert`` (``Judge.publish``, the
        one assembly). The rule is ``sdp.judge.judgement`` (one compiled call,
        ``kernels.certificate.judge_trial``) on the step's numbers with the proven round-off
        allowance of building Q (:meth:`cost_roundoff`). False (the general route decides,
        from its start) unless the candidate is feasible, sigma > 0 (a zero allowance is never
        taken on trust), H is the step's y applied to its Qn bit for bit, and the verdict is
        certified and consistent."""
        assert self.step is not None
        judge = self.step.core.certifier.judge
        thr = judge.thresholds
        q_scale, cost_n, max_viol = float(q_scale), float(cost_n), float(max_viol)
        if not (max_viol <= thr.feasibility_tol and math.isfinite(cost_n)):
            return False
        if not (self._step_sigma > 0.0 and math.isfinite(self._step_sigma)):
            return False
        if not (_kc.certificate_matrix(out[22], y, judge.mats_flat) == Hn).all():
            return False  # a multiplier that is not the one H was built with
        B, rad, round_off = float(out[14]), float(out[15]), float(out[13])
        ev0, ev1, eps = float(ev[0]), float(ev[1]), float(eps)
        scale_h, rho = h_scale(y), float(y[0] / judge.norm0)
        lower, gap, inconsistent, certified, cost_up, allow = judgement(
            cost_n, ev0, rho, eps, round_off, B, Hn, scale_h, self.cost_roundoff(), q_scale, thr
        )
        if not certified or inconsistent:
            return False
        cert = judge.publish(
            True,
            False,
            eps,
            ev0,
            ev1,
            y,
            Hn,
            lower,
            gap,
            CertificateMethod.LEAST_SQUARES,
            cost_up,
            allow,
            scale_h,
            q_scale,
            cost_n,
            B,
            rad,
        )
        cert.from_step = True
        self.step_cert = cert
        return True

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
        _ = self.meas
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


def compiled_cost_roundoff(a, r, sig, abar, s) -> CostRoundoff:
    """Forward error of the Q of ``kernels.range_certificate.certified_fix``
    (``problems.range_only.range_cost_roundoff``) from the data conditioned as the kernel does
    (centred on abar, scaled by 1/s; sigma in one call, ``kernels.roundoff.range_sigma``): its
    rows differ from these by round-off only, covered by the margin of sigma (gamma_8)."""
    weighted = sig is not None
    sigma = _kro.range_sigma(a, r, sig if weighted else _EMPTY, weighted, abar, float(s))
    return step_cost_roundoff(float(sigma), len(r))


def step_cost_roundoff(sigma: float, n: int) -> CostRoundoff:
    """:func:`compiled_cost_roundoff` of ``n`` ranges for its ``sigma`` (``range_sigma``, also
    returned by ``certified_fix``)."""
    return CostRoundoff(sigma * _ONE_GAMMA_8, _GAMMA_12, _gamma_rows(n))


_ONE_GAMMA_8, _GAMMA_12 = 1.0 + gamma(8), gamma(12)


@functools.lru_cache(maxsize=256)
def _gamma_rows(n: int) -> float:
    """``gamma_(n+24) + gamma_12`` of :func:`step_cost_roundoff` (cached per n)."""
    return gamma(n + 24) + gamma(12)


def published_cost(
    est: Estimate, meas: RangeMeasurements, thresholds, arrays: tuple | None = None
) -> Estimate:
    """``est`` with its cost evaluated directly at the published position from the raw data
    (weighted eq 26, ``problems.range_only.range_cost``), not as x^T Q x of the conditioned Q:
    exact to ``gamma_(N+8) f + 2 sqrt(f e) + e`` with ``e = gamma_8^2 sum_k w_k (d_k^2 +
    |m_k - theta|^2)^2`` (docs/certificate-radius.md, "Published cost"); no certificate when
    the weights span more than ``thresholds.max_weight_span`` (``weight_span_verdict``).
    ``arrays``: the contiguous (anchors, ranges, sigmas) of ``_RangeStepKernel.arrays``, which
    give both numbers in one call (``kernels.roundoff.range_published``)."""
    p = est.position
    if p is None or not np.isfinite(p).all():
        return est
    weighted = meas.sigmas is not None
    if arrays is not None:
        a, r, sig = arrays
        cost, span = _kro.range_published(
            a, r, sig, weighted, np.ascontiguousarray(p, dtype=np.float64)
        )
        if math.isfinite(cost):
            est.cost = float(cost)
            if weighted and est.certified:
                weight_span_verdict(est, float(span), thresholds)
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
        self._step: _RangeStepKernel | None = None
        if (
            self._core is not None
            and self.config.strategy == Strategy.LOCAL_CERTIFY
            and _RangeStepKernel.applies(self._core, self.lifter.lifting)
        ):
            self._step = _RangeStepKernel(self._core)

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
            step = self._step
            if step is not None and step.core is not self._core:
                step = None  # built for another constraint set
            arrays = None if step is None else _RangeStepKernel.arrays(meas)
            if arrays is None or len(arrays[1]) < max(self.min_measurements, 1):
                validate_ranges(meas, 3)  # the compiled step validates its numbers itself
                if n < self.min_measurements:
                    raise InvalidMeasurement(f"{n} anchors, need at least {self.min_measurements}")
                step = arrays = None
            est = self._estimate(meas, init, t_start, arrays, step)
            return published_cost(est, meas, self.config.thresholds, arrays)

        return run_guarded(solve, self.config, n, stamp, t_start)

    def _estimate(self, meas, init, t_start, arrays=None, step=None) -> Estimate:
        t0 = time.perf_counter()
        core = self._core or SolverCore(
            self.lifter.get_A0(),
            checked_constraints(self.provider, self.lifter, {"anchors": meas.anchors}),
            self.config,
        )
        init_raw = None
        if init is not None:
            init_raw = np.ascontiguousarray(init, dtype=np.float64).reshape(-1)
            if init_raw.shape != (3,):
                raise InvalidMeasurement(f"initial position needs 3 values, got {init_raw.shape}")
        prob = _RangeAdapter(self.lifter, None, 1.0, meas, step, arrays, init_raw)
        timings = {"condition": (time.perf_counter() - t0) * 1e3}
        res = core.run(prob, init_raw, t_start)
        timings.update(res.timings)
        if res.status == Status.SOLVER_ERROR or res.theta is None:
            return Estimate(
                status=Status.SOLVER_ERROR, reason=res.reason, method=res.method, timings=timings
            )
        cond = prob.cond
        assert cond is not None
        weighted = meas.sigmas is not None
        est = self.result_estimate(res, cond, weighted, timings)
        found = None
        if res.from_step and prob.step_out is not None:  # computed with this certificate's H
            theta_c, info_ev, cov_c, twin, twin_cost, q_norm = prob.step_out
            est.covariance = self.information_covariance(
                info_ev, cov_c, res, weighted, cond, len(meas)
            )
            if est.ok and np.isfinite(twin).all():
                found = ambiguity.mirror_verdict(
                    twin,
                    theta_c,
                    twin_cost,
                    res.cost,
                    len(meas),
                    weighted,
                    cond.scale,
                    q_norm,
                    self.config.thresholds,
                )
        else:
            if res.H is not None:
                est.covariance = self._covariance(res, prob, cond, len(meas))
            if est.ok:
                theta_c = np.asarray(res.theta, dtype=float).reshape(3)
                found = ambiguity.range_mirror(
                    prob, theta_c, res.cost, len(meas), weighted, cond.scale, self.config.thresholds
                )
        if est.ok:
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
