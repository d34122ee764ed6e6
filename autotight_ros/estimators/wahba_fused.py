"""Certified Wahba ``local_certify`` in one compiled call plus one Python verdict.

The general path (``WahbaEstimator._estimate`` -> ``SolverCore.run_local_certify`` ->
``Certifier.certify``) makes ~10-15 kernel calls per pose with Python bookkeeping between them.
Here ``kernels.wahba_fused.local_certify_wahba`` runs the same kernels in the same order in one
call (conditioning, initial guess(es), Newton, re-centring, certificate preamble, rotation-frame
candidates with their round-off allowances, the bound B, the radius, the covariance, the rotation
variance) and returns plain numbers. :meth:`FusedLocalCertify.estimate` then applies the rules of
the general path to them, through the same functions: ``sdp.judge.trial_verdict`` for every
candidate (lower bound, RDG, eps, inconsistency), ``sdp.judge.radius_verdict`` (radius
thresholds) and ``rank_one_svr``,
``wahba_verdicts.information_verdict`` / ``pose_checks`` (covariance, observability, rotation
std). Only a pose that the frame certifies with nothing unusual on the way is answered here; in
every other case (no candidate certifies, any inconsistency, radius over the thresholds, a kernel
hand-back, a stop hint that disagrees with the verdict) it returns None and the caller runs the
general path from the start, which then decides as it always did. Used for the
``local_certify`` strategy without an initial pose or a time budget.
"""

from __future__ import annotations

import time

import numpy as np

from autotight_ros.estimators.wahba_verdicts import (
    finish_estimate,
    information_verdict,
    wahba_radius_units,
)
from autotight_ros.kernels import wahba_fused as _kf
from autotight_ros.local import q_solvers
from autotight_ros.problems.base import CostRoundoff, gamma
from autotight_ros.problems.wahba import wahba_cost_roundoff
from autotight_ros.sdp import radius
from autotight_ros.sdp.candidates import FRAME_NEWTON_STEPS
from autotight_ros.sdp.judge import (
    allowance_terms,
    radius_extra,
    radius_verdict,
    raised_radius,
    rank_one_svr,
    trial_verdict,
    with_roundoff,
)
from autotight_ros.sdp.multiplier_search import Z_RADIUS
from autotight_ros.types import CertificateMethod, Estimate, Method, Pose, Status, Strategy

_METHODS = (
    Method.local(CertificateMethod.LEAST_SQUARES),
    Method.local(CertificateMethod.FAMILY_NEWTON),
)


class _Units:
    """The ``radius_units`` hook of ``sdp.judge.radius_verdict`` for the fused result (t'' = 0)."""

    __slots__ = ("scale", "u")

    def __init__(self, scale: float, u: np.ndarray):
        self.scale, self.u = scale, u

    def radius_units(self, lifted_radius: float, x) -> tuple[float, float]:
        return wahba_radius_units(self.scale, self.u, lifted_radius)


class FusedLocalCertify:
    """The fused path for one ``SolverCore`` (its constraint set and thresholds)."""

    def __init__(self, arrays: tuple, thresholds):
        (frame_arrays, mats_rows, mats_flat, h_target, norm0, h_index) = arrays
        Ur, P0, Mc, fmats_flat, span_pinv, Sk_rows, N0 = frame_arrays
        self._arrays = tuple(
            np.ascontiguousarray(a, dtype=float)
            for a in (Ur, P0, Mc, fmats_flat, span_pinv, Sk_rows, N0, mats_rows, mats_flat)
        )
        self.thresholds = thr = thresholds
        params = np.zeros(_kf.N_PARAMS)
        params[_kf.P_H_TARGET], params[_kf.P_NORM0], params[_kf.P_H_INDEX] = (
            h_target,
            norm0,
            h_index,
        )
        params[_kf.P_MAX_ITER], params[_kf.P_TOL] = q_solvers.MAX_ITER, q_solvers.TOL
        params[_kf.P_NEWTON_STOP], params[_kf.P_STEP_FLOOR] = (
            q_solvers.NEWTON_STOP,
            q_solvers.STEP_FLOOR,
        )
        params[_kf.P_MAX_BACKTRACK] = q_solvers.MAX_BACKTRACK
        params[_kf.P_FRAME_STEPS], params[_kf.P_Z_RADIUS] = FRAME_NEWTON_STEPS, Z_RADIUS
        params[_kf.P_RDG_MAX], params[_kf.P_EPS_MAX] = thr.rdg_max, thr.eps_max
        params[_kf.P_RDG_FLOOR] = thr.rdg_floor_rel
        params[_kf.P_ROUND] = radius.ROUNDOFF_TOL
        params[_kf.P_FEAS] = thr.feasibility_tol
        self._params = params

    @classmethod
    def of(cls, core, config) -> FusedLocalCertify | None:
        """The fused path of ``core``, or None where it does not apply (the ``sdp`` strategy, a
        time budget, no Wahba rotation frame)."""
        if config.strategy != Strategy.LOCAL_CERTIFY or config.max_solve_ms:
            return None
        arrays = core.certifier.fused_arrays()
        if arrays is None or core.certifier.constraints.n != 13:
            return None
        return cls(arrays, config.thresholds)

    @staticmethod
    def cost_roundoff(checked, p_bar: np.ndarray) -> CostRoundoff:
        """Forward error of the kernel's Q (``problems.wahba.wahba_cost_roundoff``) from the
        data conditioned as the kernel does (centred, scaled by 1/s, W' = s^2 W, shifted by
        p_bar): its rows differ from these by round-off only, covered by a gamma_8 margin."""
        s = checked.scale
        cr = wahba_cost_roundoff(checked.mc / s, checked.p / s, checked.W, p_bar)
        return CostRoundoff(cr.sigma * s * s * (1.0 + gamma(8)), cr.gamma_data, cr.gamma_q)

    def estimate(self, checked, both_starts: bool, near_collinear: bool) -> Estimate | None:
        """Certified Estimate of the validated data ``checked`` (estimators.wahba._Checked), or
        None: then the general path must run (module docstring). ``both_starts``: Newton also
        from the closed form (fewer than ``BOTH_STARTS_BELOW`` landmarks)."""
        t0 = time.perf_counter()
        params = self._params.copy()
        params[_kf.P_SCALE], params[_kf.P_RANK] = checked.scale, checked.rank
        params[_kf.P_BOTH] = 1.0 if both_starts else 0.0
        try:
            code, C, t, cov, nums, trials = _kf.local_certify_wahba(
                checked.mc, checked.p, checked.W, checked.mbar, params, *self._arrays
            )
        except (ValueError, ArithmeticError, np.linalg.LinAlgError):  # e.g. LAPACK on NaN:
            return None  # the general path meets the same case and reports it
        if code != _kf.OK:
            return None
        (
            q_scale,
            cost_n,
            B,
            lifted,
            _scale_h,
            ev_c0,
            ev_c5,
            w0,
            w5,
            w_finite,
            rot_var,
            pb0,
            pb1,
            pb2,
        ) = nums.tolist()
        thr = self.thresholds
        verdict = None
        bound = lambda: B
        rows = trials.tolist()
        for i, (family, min_eig, second_eig, eps, rho, rnd) in enumerate(rows):
            lower_n, gap, inconsistent, certified = trial_verdict(
                cost_n, min_eig, rho, eps, rnd, bound, None, thr
            )
            if inconsistent or (certified and i != len(rows) - 1):
                return None  # the general path reports / picks this one
            verdict = (family, second_eig, lower_n, gap, certified)
        if verdict is None or not verdict[4]:
            return None
        family, second_eig, lower_n, gap, _ = verdict
        p_bar = np.array([pb0, pb1, pb2])
        # the round-off of H and of building Q (docs/certificate-radius.md)
        cost_up, allowance = allowance_terms(
            self.cost_roundoff(checked, p_bar), q_scale, cost_n, _scale_h, B, lower_n
        )
        lower_n, gap, certified = with_roundoff(lower_n, gap, True, cost_n, cost_up, allowance, thr)
        if not certified:
            return None
        lifted = raised_radius(
            lifted, radius_extra(cost_n, cost_up, allowance, _scale_h, B), _scale_h, B
        )
        pos, rot, why = radius_verdict(_Units(checked.scale, 0.0 - p_bar), lifted, None, thr)
        if why:
            return None
        pose = Pose(C=C, t=t)
        est = Estimate(
            status=Status.CERTIFIED,
            certified=True,
            method=_METHODS[int(family)],
            pose=pose,
            position=pose.position,
            svr=rank_one_svr(second_eig, thr),
            rdg=gap,
            cost=cost_n * q_scale,
            dual_cost=lower_n * q_scale,
            radius_pos_m=pos,
            radius_rot_deg=rot,
        )
        why, observable = information_verdict(ev_c0, ev_c5, w_finite > 0.0, w0, w5)
        finish_estimate(est, cov, why, observable, near_collinear, thr, rot_var)
        est.timings["fused"] = (time.perf_counter() - t0) * 1e3
        return est
