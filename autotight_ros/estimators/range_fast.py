"""Compiled route of a certified range-only fix (z lifting, ``local_certify``).

The numbers of one fix come from one compiled call (``kernels.range_certificate.certified_fix``:
conditioning, Q, start, local solve, certificate preamble, min-norm multipliers, H and its
eigenvalues, bound B, radius, covariance information, mirror twin). Every decision is then taken
by the judge the general path uses: ``sdp.judge.Judge.evaluate`` (lower bound, RDG, eps,
round-off / inconsistency), ``Judge.certificate``, ``core.local_certify_verdict`` (radius
thresholds, SVR), ``ambiguity.mirror_verdict`` and ``RangeOnlyEstimator.check_unique`` (mirror
twin, fewer than 4 ranges), ``RangeOnlyEstimator.information_covariance``.

The route answers only a fix that certifies; anything else (invalid data, the coplanar start, a
min-norm system whose rank is not clearly full, a candidate the certificate rejects, a radius
above the threshold) returns None and the caller runs the general path from the start, which
then gives the reference answer (uncertified result, eps-SDP, SDP fallback, error message).
"""

from __future__ import annotations

import math
import time

import numpy as np

from autotight_ros.estimators import ambiguity
from autotight_ros.estimators.core import CoreResult, local_certify_verdict
from autotight_ros.kernels.range_certificate import certified_fix
from autotight_ros.local import q_solvers
from autotight_ros.problems.base import CostRoundoff, gamma
from autotight_ros.problems.range_only import RangeConditioning, range_cost_roundoff
from autotight_ros.sdp import radius
from autotight_ros.sdp.candidates import QR_MIN_RATIO
from autotight_ros.sdp.judge import LazyBound
from autotight_ros.types import CertificateMethod, Estimate, Method, Strategy

#: the compiled min-norm multipliers are used only when the last pivot of the QR is this many
#: times above the strictest cut-off of ``LocalMultipliers.min_norm_multipliers`` (QR_MIN_RATIO; the
#: rank cut-offs are smaller): the reference then takes the same full-rank QR branch, whose
#: solution is unique, so both differ by round-off only
RANK_MARGIN = 100.0

_EMPTY = np.zeros(0)


class _Units:
    """The range adapter's ``radius_units`` (``fn``, reads only ``scale``) for a known
    conditioning scale."""

    __slots__ = ("scale", "_fn")

    def __init__(self, scale: float, fn):
        self.scale, self._fn = scale, fn

    def radius_units(self, lifted_radius: float, x):
        return self._fn(self, lifted_radius, x)


class CompiledRangeFix:
    """The compiled route of one :class:`RangeOnlyEstimator` (module docstring)."""

    @staticmethod
    def applies(estimator) -> bool:
        """z lifting, ``local_certify``, a fixed constraint set without a
        certificate frame and without redundancy, no time budget (the general path checks it
        between stages)."""
        core, cfg = estimator._core, estimator.config
        if not (
            core is not None
            and estimator.lifter.lifting == "z"
            and cfg.strategy == Strategy.LOCAL_CERTIFY
            and cfg.max_solve_ms is None
        ):
            return False
        cert = core.certifier
        return (
            cert.frame_source is None
            and not cert.has_redundancy
            and cert.constraints.n == 5
            and len(cert.constraints.mats) <= 5
        )

    def __init__(self, estimator, init_rcond: float, min_anchors: int, radius_units):
        """``init_rcond``: the start test of ``_RangeAdapter._initial_position``;
        ``min_anchors``: fewer ranges are never certified (``check_unique``); ``radius_units``:
        ``_RangeAdapter.radius_units`` (passed in: range_only imports this module)."""
        self.estimator = estimator
        self.judge = judge = estimator._core.certifier.judge
        self.thresholds = estimator.config.thresholds
        self.min_ranges = max(estimator.min_measurements, min_anchors)
        self._radius_units = radius_units
        self._args = (
            judge.mats_rows,
            judge.mats_flat,
            float(judge.h_target),
            float(judge.constraints.norms[0]),
            int(judge.h_index),
            float(init_rcond),
            q_solvers.RANGE_MAX_ITER,
            q_solvers.RANGE_TOL,
            q_solvers.LM_INITIAL_DAMPING,
            q_solvers.NEWTON_STOP,
            q_solvers.STEP_FLOOR,
            q_solvers.MAX_BACKTRACK,
            radius.ROUNDOFF_TOL,
        )
        self._rank_min = RANK_MARGIN * QR_MIN_RATIO

    @staticmethod
    def cost_roundoff(a, r, sig, abar, s) -> CostRoundoff:
        """Forward error of the kernel's Q (``problems.range_only.range_cost_roundoff``) from
        the data conditioned as the kernel does (centred on abar, scaled by 1/s): its rows
        differ from these by round-off only, covered by the margin of sigma (gamma_4)."""
        ac = (a - abar) / s
        rc = r / s
        w = None
        if sig is not None:
            v = (sig / s) ** 2
            w = 1.0 / (4.0 * v * (rc * rc + v))
        cr = range_cost_roundoff(ac, rc, w, np.ones(1))
        return CostRoundoff(cr.sigma * (1.0 + gamma(8)), cr.gamma_data, cr.gamma_q)

    def estimate(self, meas, init) -> Estimate | None:
        """The certified Estimate of ``meas`` (``init``: start in original units or None), or
        None when the general path must decide."""
        t0 = time.perf_counter()
        try:
            a = np.ascontiguousarray(meas.anchors, dtype=np.float64)
            r = np.ascontiguousarray(meas.ranges, dtype=np.float64)
            sig = (
                None if meas.sigmas is None else np.ascontiguousarray(meas.sigmas, dtype=np.float64)
            )
            ini = None if init is None else np.ascontiguousarray(init, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError, AttributeError):
            return None
        n = r.shape[0] if r.ndim == 1 else -1
        if (
            a.ndim != 2
            or a.shape != (n, 3)
            or n < self.min_ranges
            or (sig is not None and sig.shape != (n,))
            or (ini is not None and ini.shape != (3,))
        ):
            return None
        (
            ok,
            abar,
            s,
            theta,
            x,
            q_scale,
            cost_n,
            max_viol,
            d,
            y,
            Hn,
            eps,
            ev,
            round_off,
            B,
            rad,
            info_ev,
            cov_c,
            twin,
            twin_cost,
            q_norm,
        ) = certified_fix(
            a,
            r,
            _EMPTY if sig is None else sig,
            sig is not None,
            _EMPTY if ini is None else ini,
            ini is not None,
            *self._args,
        )
        thr, judge = self.thresholds, self.judge
        # Certifier.certify: feasible candidate; the min-norm multipliers of its QR branch
        if not (
            ok
            and max_viol <= thr.feasibility_tol
            and math.isfinite(cost_n)
            and d[-1] > self._rank_min * d[0]
        ):
            return None
        bound = LazyBound(B)
        trial = judge.evaluate(
            None,
            x,
            cost_n,
            y,
            bound,
            CertificateMethod.LEAST_SQUARES,
            Hn,
            (eps, ev),
            round_off,
            cost_roundoff=self.cost_roundoff(a, r, sig, abar, s),
            q_scale=float(q_scale),
        )
        if not trial.certified:
            return None
        # the radius of this trial came with the numbers (Judge.lifted_radius's kernel)
        certificate = judge.certificate(trial, q_scale, cost_n, x, bound, lifted=rad)
        res = local_certify_verdict(
            CoreResult(method=Method.LOCAL_CERTIFY),
            _Units(s, self._radius_units),
            theta,
            x,
            certificate,
            thr,
        )
        if not res.certified:
            return None
        weighted, est_ = sig is not None, self.estimator
        cond = RangeConditioning(abar=abar, scale=s)
        est = est_.result_estimate(res, cond, weighted, {"fused": (time.perf_counter() - t0) * 1e3})
        est.covariance = est_.information_covariance(info_ev, cov_c, res, weighted, cond, n)
        found = None
        if math.isfinite(twin[0]) and math.isfinite(twin[1]) and math.isfinite(twin[2]):
            found = ambiguity.mirror_verdict(
                twin, theta, twin_cost, res.cost, n, weighted, s, q_norm, thr
            )
        est_.check_unique(est, found, cond, n)
        return est
