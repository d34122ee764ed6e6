"""Certified matrix-weighted Wahba pose estimation (paper 001 Problem 18).

Conditioning (documented in docs/core-sdp.md): ``problems.wahba.condition_wahba`` centres the
landmarks and scales lengths by their RMS spread s (W' = s^2 W, cost value unchanged); in addition
the measured points are shifted by the translation t_svd of the scalar-weighted closed form
(p_bar = -t_svd), so that the conditioned translation t'' = (t - C m_bar)/s + p_bar is ~0 at the
solution (|x|^2 ~ 4) and Q is well scaled. The sdp layer further divides Q by its Frobenius norm.
"""
from __future__ import annotations

import time
from typing import Optional

import numpy as np

from autotight_ros.estimators.config import EstimatorConfig
from autotight_ros.estimators.constraints import ConstraintProvider, make_provider
from autotight_ros.estimators.core import BudgetExceeded, CoreResult, SolverCore
from autotight_ros.geometry.so3 import hat
from autotight_ros.local.wahba_gn import gauss_newton_se3, svd_closed_form
from autotight_ros.problems.wahba import WahbaLifter, condition_wahba, validate_measurements
from autotight_ros.sdp.covariance import fim_covariance
from autotight_ros.types import Estimate, InvalidMeasurement, Pose, WahbaMeasurements

DEFAULT_MIN_LANDMARKS = 4
#: relative singular value of the centred landmark matrix below which it counts as rank-deficient
RANK_TOL = 1e-6
#: certified poses need a Fisher information with lambda_min / lambda_max above this (conditioned
#: units): a global optimum of an unobservable problem is not a usable pose
OBSERVABILITY_RCOND = 1e-9
_GENERATORS = np.stack([hat(e).reshape(-1, order="F") for e in np.eye(3)], axis=1)  # vec(e_i^)


class _Conditioned:
    """Measurements in conditioned coordinates and the map back to the original pose."""

    def __init__(self, meas: WahbaMeasurements):
        cm, self.cond = condition_wahba(meas)
        # shift the points by the closed-form translation so that t'' ~ 0 at the solution
        self.p_bar = -svd_closed_form(cm).t
        self.meas = WahbaMeasurements(cm.landmarks, cm.points - self.p_bar, cm.weights, cm.ids)

    def to_original(self, pose: Pose) -> Pose:
        return self.cond.to_original(Pose(C=pose.C, t=pose.t - self.p_bar))

    def to_conditioned(self, pose: Pose) -> Pose:
        p = self.cond.to_conditioned(pose)
        return Pose(C=p.C, t=p.t + self.p_bar)

    def chart_jacobian(self, pose_orig: Pose) -> np.ndarray:
        """L = dx''/d[delta p_world, psi_world] (paper 001 eq 35 adapted to world-frame
        perturbations C = C_bar exp(-psi^), p = p_bar + delta p, and to the conditioned x'')."""
        C, s = pose_orig.C, self.cond.scale
        L = np.zeros((13, 6))
        L[:9, 3:] = -np.kron(np.eye(3), C) @ _GENERATORS
        L[9:12, :3] = C / s
        L[9:12, 3:] = C @ hat(pose_orig.position - self.cond.mbar) / s
        return L


class _WahbaAdapter:
    def __init__(self, lifter: WahbaLifter, cm: WahbaMeasurements):
        self.lifter, self.meas = lifter, cm
        self.Q = lifter.get_Q(cm)
        W = cm.weights
        self._Wsum_min = float(np.linalg.eigvalsh(W.sum(axis=0))[0])
        # t_C = (sum W)^-1 sum_k W_k (C m_k - m~_k) = M vec(C) - t_0, linear in vec(C), |vec C| = sqrt 3
        Wsum_inv = np.linalg.inv(W.sum(axis=0))
        M = Wsum_inv @ np.tensordot(W, cm.landmarks, axes=([0], [0])).transpose(0, 2, 1).reshape(3, 9)
        t0 = Wsum_inv @ (W @ cm.points[:, :, None]).sum(axis=0)[:, 0]
        self._t_c = float(np.linalg.norm(M, 2) * np.sqrt(3.0) + np.linalg.norm(t0))

    def local_solve(self, init: Optional[Pose]) -> Pose:
        start = init if init is not None else svd_closed_form(self.meas)
        return gauss_newton_se3(self.meas, start).pose

    def refine(self, pose: Pose) -> Pose:
        return gauss_newton_se3(self.meas, pose).pose

    def lift(self, pose: Pose) -> np.ndarray:
        return self.lifter.lift(pose)

    def theta_from_x(self, x) -> Pose:
        return self.lifter.theta_from_x(x)

    def x_norm_sq_bound(self, cost_upper: float) -> float:
        """|x*|^2 = |C|_F^2 + |t*|^2 + 1 <= 4 + (sqrt(f_hat / lambda_min(sum W)) + |t_C|max)^2,
        since for fixed C the cost is >= (t - t_C)^T (sum W) (t - t_C) and
        t_C = M vec(C) - t_0 with |vec(C)| = sqrt(3), so |t_C| <= |M|_2 sqrt(3) + |t_0|."""
        t_max = np.sqrt(max(cost_upper, 0.0) / self._Wsum_min) + self._t_c
        return 4.0 + t_max**2


def landmark_rank(landmarks) -> int:
    """Rank of the centred landmark matrix (3: general, 2: coplanar, 1: collinear)."""
    m = np.asarray(landmarks, dtype=float)
    if len(m) < 2:
        return 0
    sv = np.linalg.svd(m - m.mean(axis=0), compute_uv=False)
    if sv[0] <= 0:
        return 0
    return int(np.sum(sv > RANK_TOL * sv[0]))


class WahbaEstimator:
    """``estimate(WahbaMeasurements, init=None) -> Estimate``; never raises on bad data."""

    def __init__(self, config: EstimatorConfig | None = None,
                 provider: ConstraintProvider | None = None):
        self.config = config or EstimatorConfig()
        self.lifter = WahbaLifter()
        self.provider = provider or make_provider(self.config, self.lifter)
        self._core: Optional[SolverCore] = None
        if not self.provider.depends_on_parameters:
            self._core = self._build_core(None)

    @property
    def min_measurements(self) -> int:
        return self.config.min_measurements or DEFAULT_MIN_LANDMARKS

    def _build_core(self, parameters) -> SolverCore:
        As = self.provider.constraints(self.lifter, parameters)
        return SolverCore(self.lifter.get_A0(), As, self.config)

    def estimate(self, meas: WahbaMeasurements, init: Optional[Pose] = None,
                 stamp: Optional[float] = None) -> Estimate:
        t_start = time.perf_counter()
        n = len(meas) if meas is not None else 0
        try:
            note = self._validate(meas)
        except InvalidMeasurement as exc:
            return Estimate(status="invalid_input", reason=str(exc), n_measurements=n, stamp=stamp,
                            method=self.config.strategy)
        try:
            est = self._estimate(meas, init, t_start)
        except BudgetExceeded as exc:
            est = Estimate(status="solver_error", reason=str(exc), method=self.config.strategy)
        except InvalidMeasurement as exc:
            est = Estimate(status="invalid_input", reason=str(exc), method=self.config.strategy)
        except (np.linalg.LinAlgError, ValueError, ArithmeticError, RuntimeError) as exc:
            est = Estimate(status="solver_error", reason=f"{type(exc).__name__}: {exc}",
                           method=self.config.strategy)
        est.n_measurements, est.stamp = n, stamp
        if note:
            est.reason = f"{note}; {est.reason}" if est.reason else note
        est.timings["total"] = (time.perf_counter() - t_start) * 1e3
        if (self.config.max_solve_ms is not None and est.ok
                and est.timings["total"] > self.config.max_solve_ms):
            est.status, est.certified = "solver_error", False
            est.reason = f"time budget of {self.config.max_solve_ms} ms exceeded"
        return est

    @staticmethod
    def _observable(H, cond: _Conditioned, pose: Pose) -> bool:
        """Fisher information (paper 001 Lemma 1) in conditioned units must be well conditioned:
        lambda_min / lambda_max >= OBSERVABILITY_RCOND."""
        if H is None:
            return False
        L = cond.chart_jacobian(pose)
        L[:, :3] *= cond.cond.scale  # position in conditioned length units
        info = L.T @ (0.5 * (H + H.T)) @ L
        ev = np.linalg.eigvalsh(0.5 * (info + info.T))
        return bool(ev[-1] > 0 and ev[0] >= OBSERVABILITY_RCOND * ev[-1])

    def _validate(self, meas) -> str:
        if meas is None:
            raise InvalidMeasurement("no measurements")
        validate_measurements(meas)
        if len(meas) < self.min_measurements:
            raise InvalidMeasurement(
                f"{len(meas)} landmarks, need at least {self.min_measurements}")
        ev = np.linalg.eigvalsh(0.5 * (meas.weights + np.swapaxes(meas.weights, 1, 2)))
        if np.any(ev[:, 0] <= 0):
            raise InvalidMeasurement("weights W_k must be positive definite")
        rank = landmark_rank(meas.landmarks)
        if rank < 2:
            raise InvalidMeasurement("landmarks are collinear (rank of centred landmarks < 2): "
                                     "rotation about their line is not observable")
        if rank == 2:
            return ("landmarks are coplanar: tightness is not guaranteed (paper 001 theorem 4 "
                    "needs non-coplanar landmarks)")
        return ""

    def _estimate(self, meas: WahbaMeasurements, init: Optional[Pose], t_start: float) -> Estimate:
        t0 = time.perf_counter()
        cond = _Conditioned(meas)
        prob = _WahbaAdapter(self.lifter, cond.meas)
        core = self._core or self._build_core({"landmarks": meas.landmarks})
        timings = {"condition": (time.perf_counter() - t0) * 1e3}
        init_c = cond.to_conditioned(init) if init is not None else None
        res: CoreResult = core.run(prob, init_c, t_start)
        timings.update(res.timings)
        if res.status == "solver_error" or res.theta is None:
            return Estimate(status="solver_error", reason=res.reason, method=res.method,
                            timings=timings)
        pose = cond.to_original(res.theta)
        est = Estimate(status=res.status, certified=res.certified, method=res.method, pose=pose,
                       position=pose.position, svr=res.svr, rdg=res.rdg, cost=res.cost,
                       dual_cost=res.dual_cost, reason=res.reason, timings=timings)
        t0 = time.perf_counter()
        if res.H is not None:
            try:
                est.covariance = fim_covariance(res.H, cond.chart_jacobian(pose))
            except ValueError as exc:
                est.reason = (est.reason + "; " if est.reason else "") + f"no covariance: {exc}"
        if est.certified and not self._observable(res.H, cond, pose):
            est.status, est.certified = "not_certified", False
            est.reason = (est.reason + "; " if est.reason else "") + (
                "pose not observable: the information matrix L^T H L is (nearly) singular, "
                "the globally optimal cost does not pin down the pose")
        timings["covariance"] = (time.perf_counter() - t0) * 1e3
        return est
