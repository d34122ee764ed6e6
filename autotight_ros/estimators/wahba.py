"""Certified matrix-weighted Wahba pose estimation (paper 001 Problem 18).

Conditioning (documented in docs/core-sdp.md): landmarks centred and lengths scaled by their RMS
spread s (as ``problems.wahba.condition_wahba``: W' = s^2 W, cost value unchanged); in addition
the measured points are shifted (p_bar) so that the conditioned translation
t'' = (t - C m_bar)/s + p_bar is ~0 at the solution (|x|^2 ~ 4) and Q is well scaled: by the
translation of the scalar-weighted closed form for the ``sdp`` strategy, and for ``local_certify``
by that of the initial guess, then exactly onto the local solution (t'' = 0) before certifying.
The sdp layer further divides Q by its Frobenius norm.

Hot path (docs/performance.md): the inputs are validated once, Q is built once (the only O(N)
work: validation, centring, one Cholesky per W_k, two small matrix products), and everything
after it (initial guess, Newton / Gauss-Newton, certificate, bound, covariance) works on 13x13
matrices. Initial guess: the minimiser of x^T Q x over unconstrained (C, t) (a 12x12 solve),
projected onto SO(3), with t re-optimised for that C; for coplanar landmarks (Q[:12, :12]
singular) the scalar-weighted closed form ``local.wahba_gn.svd_closed_form`` instead, and with
fewer than ``BOTH_STARTS_BELOW`` landmarks both (the lower local minimum is kept).
"""

from __future__ import annotations

import functools
import math
import time

import numpy as np

from autotight_ros.constraints.check import checked_constraints
from autotight_ros.constraints.factory import make_provider
from autotight_ros.constraints.providers import ConstraintProvider
from autotight_ros.estimators.batch import estimate_many
from autotight_ros.estimators.config import EstimatorConfig
from autotight_ros.estimators.core import CoreResult, LocalStep, SolverCore, run_guarded
from autotight_ros.estimators.wahba_verdicts import (  # noqa: F401 (names kept importable here)
    FIM_RCOND,
    OBSERVABILITY_RCOND,
    finish_estimate,
    information_verdict,
    pose_checks,
    wahba_radius_units,
)
from autotight_ros.kernels import roundoff as _kro
from autotight_ros.kernels import wahba_fused as _kf
from autotight_ros.kernels import wahba_terms as _kw
from autotight_ros.local import q_solvers
from autotight_ros.local.q_solvers import gauss_newton_wahba_q
from autotight_ros.local.wahba_gn import weighted_closed_form
from autotight_ros.problems.base import CostRoundoff, gamma
from autotight_ros.problems.wahba import WahbaLifter, wahba_cost_matrix
from autotight_ros.problems.wahba_frame import RotationFrame
from autotight_ros.sdp import judge as _judge
from autotight_ros.sdp import radius
from autotight_ros.sdp.candidates import FRAME_NEWTON_STEPS, Evaluated
from autotight_ros.sdp.judge import Certificate, h_margin, h_scale, weight_span_verdict
from autotight_ros.sdp.multiplier_search import Z_RADIUS
from autotight_ros.types import (
    CertificateMethod,
    Estimate,
    InvalidMeasurement,
    Method,
    Pose,
    Status,
    WahbaMeasurements,
)

DEFAULT_MIN_LANDMARKS = 4
#: with fewer landmarks than this, Newton runs from both the Q-based and the closed-form start
BOTH_STARTS_BELOW = 12
#: relative singular value of the centred landmark matrix below which it counts as rank-deficient
RANK_TOL = 1e-6
_COPLANAR_NOTE = (
    "landmarks are coplanar: tightness is not guaranteed (paper 001 theorem 4 "
    "needs non-coplanar landmarks)"
)


#: second / first singular value of the centred landmarks below this: (near-)collinear (wording)
NEAR_COLLINEAR_RATIO = 1e-2


_COLLINEAR_NOTE = (
    "landmarks (near-)collinear: rotation about their line is ambiguous "
    "(a certificate additionally needs a small rotation std)"
)


def _near_collinear(ck: _Checked) -> bool:
    return ck.note == _COLLINEAR_NOTE


def weight_span(W: np.ndarray, limit: float, bound: tuple[float, float] | None = None) -> float:
    """Largest / smallest eigenvalue over the symmetric definite W_k (N, 3, 3), or an upper
    bound of it when that is <= ``limit``: lambda_max <= tr, lambda_min >= det / (tr / 2)^2
    (the other two eigenvalues have a product <= (tr / 2)^2); the eigenvalues only above it.
    ``bound``: ``kernels.roundoff.weight_span_bound(W)`` when a kernel computed it already."""
    tr_max, low = _kro.weight_span_bound(W) if bound is None else bound
    if low > 0 and tr_max / low * (1.0 + 1e-9) <= limit:
        return tr_max / low
    ev = np.linalg.eigvalsh(W)
    return float(ev[:, -1].max() / ev[:, 0].min()) if ev[:, 0].min() > 0 else math.inf


class _Checked:
    """Validated arrays of one WahbaMeasurements (validation runs once per estimate)."""

    def __init__(self, meas: WahbaMeasurements, min_landmarks: int):
        if meas is None:
            raise InvalidMeasurement("no measurements")
        # contiguous float64: the kernels are compiled for that layout only (a strided view
        # would otherwise compile a second specialisation on the first such message)
        asc = np.ascontiguousarray
        m = asc(meas.landmarks, dtype=float)
        p = asc(meas.points, dtype=float)
        W = asc(meas.weights, dtype=float)
        n = len(m)
        if m.shape != (n, 3) or p.shape != (n, 3) or W.shape != (n, 3, 3):
            raise InvalidMeasurement(
                f"Wahba data needs landmarks (N,3), points (N,3), weights (N,3,3); got {m.shape}, "
                f"{p.shape}, {W.shape}"
            )
        if n == 0:
            raise InvalidMeasurement("Wahba problem has no measurements")
        # the entry sum comes with the validation terms, in one call; only when it is not finite
        # are the entries checked one by one (a sum of huge finite values may overflow without
        # any entry being non-finite)
        total, pd, Ws, mbar, mc, ev = _kw.validated_terms(m, p, W)
        if not math.isfinite(total):
            if not (np.all(np.isfinite(m)) and np.all(np.isfinite(p)) and np.all(np.isfinite(W))):
                raise InvalidMeasurement("Wahba data contains non-finite values")
            pd, Ws, mbar, mc, ev = _kw.checked_terms(m, p, W)  # finite entries, sum overflowed
        if n < min_landmarks:
            raise InvalidMeasurement(f"{n} landmarks, need at least {min_landmarks}")
        if not pd:
            raise InvalidMeasurement("weights W_k must be positive definite")
        ev = ev.tolist()  # squared singular values of mc
        e0, e1, e2 = ev
        sv0, sv1, sv2 = math.sqrt(max(e0, 0.0)), math.sqrt(max(e1, 0.0)), math.sqrt(max(e2, 0.0))
        cut = RANK_TOL * sv2
        self.rank = (sv0 > cut) + (sv1 > cut) + (sv2 > cut) if (sv2 > 0 and n >= 2) else 0
        if self.rank < 2:
            raise InvalidMeasurement(
                "landmarks are collinear (rank of centred landmarks < 2): "
                "rotation about their line is not observable"
            )
        self.note = _COPLANAR_NOTE if self.rank == 2 else ""
        if sv2 > 0 and sv1 < NEAR_COLLINEAR_RATIO * sv2:
            self.note = _COLLINEAR_NOTE
        self.n, self.mbar, self.mc, self.p, self.W = n, mbar, mc, p, Ws
        self.raw = (m, W)  # contiguous as given (the published cost)
        s = math.sqrt(max(sum(ev), 0.0) / n)  # RMS distance to the centroid (condition_wahba)
        self.scale = s if (math.isfinite(s) and s >= 1e-9) else 1.0


_GAMMA_8 = gamma(8)
_ONE_GAMMA_8 = 1.0 + _GAMMA_8
_ONE_GAMMA_4, _GAMMA_16 = 1.0 + gamma(4), gamma(16)  # CostRoundoff.terms, the judge's scaling


@functools.lru_cache(maxsize=256)
def _gamma_q(n: int) -> float:
    """``gamma(n + 28) + gamma(4)``, the gamma_q of ``wahba_cost_roundoff`` for n landmarks
    (memoised: the same number for every pose with n landmarks)."""
    return gamma(n + 28) + gamma(4)


class _Conditioned:
    """Conditioned problem: Q' (13x13) of the centred, scaled data, an initial pose, and the
    shifted Q'' = T^T Q' T (x' = T x'': t' = t'' - p_bar h) with the map back to the original
    pose. The constraints involve only C and h, so every shift maps the feasible set onto itself
    and leaves the certificate unchanged in exact arithmetic; it only improves the scaling.

    ``shift="closed_form"``: p_bar = -t of the scalar-weighted closed form (the estimators' SDP
    strategy, as before); ``shift="initial"``: p_bar = -t of the initial guess (local_certify,
    which re-centres on its local solution with :meth:`recentre`). ``meas`` gives the shifted
    problem as measurements (x^T Q x = their cost)."""

    def __init__(
        self, meas: WahbaMeasurements, checked: _Checked | None = None, shift: str = "closed_form"
    ):
        ck = checked or _Checked(meas, 1)
        s = self.scale = ck.scale
        self.mbar = ck.mbar
        self.Q1: np.ndarray | None = None
        self._sigma = math.nan  # set by at_solution (there Q1 is None)
        self._m_c, self._p_c, self._W = ck.mc / s, ck.p / s, ck.W
        self._raw = (ck.mc, ck.p)  # centred, unscaled (cost_roundoff)
        self.Q1 = wahba_cost_matrix(self._m_c, self._p_c, ck.W) * (s * s)  # W' = s^2 W
        closed = None
        if shift == "closed_form" or ck.rank < 3 or ck.n < BOTH_STARTS_BELOW:
            closed = weighted_closed_form(self._m_c, self._p_c, ck.W)
        self.C0, self._t0 = self._initial_guess(self.Q1, closed, ck)
        # few landmarks: the unconstrained fit is poor (starrynight steps with 5-9 landmarks
        # ended in local minima from it, not from the closed form), so both starts are tried
        self._starts = [(self.C0, self._t0)]
        if closed is not None and ck.n < BOTH_STARTS_BELOW and self.C0 is not closed.C:
            self._starts.append((closed.C, closed.t))
        self._meas: WahbaMeasurements | None = None
        if shift == "closed_form":
            if closed is None:  # built above for this shift
                raise RuntimeError("closed form missing")
            self.shift_to(-closed.t)
        else:
            self.shift_to(-self._t0)

    @classmethod
    def at_solution(
        cls, ck: _Checked, p_bar: np.ndarray, Q: np.ndarray, sigma: float
    ) -> _Conditioned:
        """The conditioning a compiled local step ended in: shifted by ``p_bar`` onto its
        solution (t'' = 0), ``Q`` the shifted cost matrix it computed, ``sigma`` its
        ``kernels.roundoff.wahba_sigma`` (computed in the same call)."""
        self = cls.__new__(cls)
        self.scale, self.mbar, self.Q1, self._sigma = ck.scale, ck.mbar, None, sigma
        self._W, self._raw = ck.W, (ck.mc, ck.p)  # _m_c, _p_c: on first use (meas)
        self.C0, self._t0, self._starts = _C0_AT_SOLUTION, _T0_AT_SOLUTION, []
        self.p_bar, self.Q, self._meas = p_bar, Q, None
        return self

    def shift_to(self, p_bar: np.ndarray) -> None:
        assert self.Q1 is not None  # built by __init__ (at_solution does not shift again)
        self.p_bar = np.asarray(p_bar, dtype=float)
        self._meas = None
        self.Q = _kw.shifted(self.Q1, self.p_bar)  # T^T Q' T, T = [I, -p_bar e_h^T on t]

    def recentre(self, t: np.ndarray) -> None:
        """Shift so that the conditioned translation t (current coordinates) becomes 0."""
        self.shift_to(self.p_bar - t)

    def cost_roundoff(self) -> CostRoundoff:
        """``problems.wahba.wahba_cost_roundoff`` of the current shift (W' = s^2 W). A Q the
        compiled local step built (:meth:`at_solution`) conditions the data in its own call: its
        rows differ from these by round-off only, covered by a gamma_8 margin."""
        mc, p = self._raw
        if self.Q1 is None:  # at_solution: the step's kernel computed sigma of its shift
            sigma = self._sigma
        else:
            sigma = _kro.wahba_sigma(mc, p, self._W, self.scale, self.p_bar)  # wahba_cost_roundoff
        margin = 1.0 if self.Q1 is not None else _ONE_GAMMA_8
        s2 = self.scale * self.scale  # as the compiled step (``kernels.wahba_fused``)
        return CostRoundoff(sigma * s2 * margin, _GAMMA_8, _gamma_q(len(mc)))

    @property
    def initial_pose(self) -> Pose:
        return Pose(C=self.C0, t=self._t0 + self.p_bar)

    @property
    def initial_poses(self) -> list[Pose]:
        """Local-solve starts in the current coordinates (one, or two with few landmarks)."""
        return [Pose(C=C, t=t + self.p_bar) for C, t in self._starts]

    def _initial_guess(self, Q1, closed: Pose | None, ck):
        """argmin over unconstrained (C, t) of x^T Q x, C projected onto SO(3), t re-optimised
        (rank-3 landmarks); the scalar-weighted closed form otherwise or if that fails."""
        if ck.rank == 3:
            ok, C, t = _kw.q_initial_guess(Q1)
            if ok:
                return C, t
        if closed is None:
            closed = weighted_closed_form(self._m_c, self._p_c, ck.W)
        return closed.C, closed.t

    @property
    def meas(self) -> WahbaMeasurements:
        """The conditioned, shifted problem as measurements (x^T Q x = their cost)."""
        if self._meas is None:
            s2 = self.scale**2
            if not hasattr(self, "_m_c"):  # at_solution: scaled on first use
                mc, p = self._raw
                self._m_c, self._p_c = mc / self.scale, p / self.scale
            self._meas = WahbaMeasurements(self._m_c, self._p_c - self.p_bar, self._W * s2)
        return self._meas

    def to_original(self, pose: Pose) -> Pose:
        t1 = pose.t - self.p_bar
        return Pose(C=pose.C.copy(), t=self.scale * t1 + pose.C.dot(self.mbar))

    def to_conditioned(self, pose: Pose) -> Pose:
        t1 = (pose.t - pose.C.dot(self.mbar)) / self.scale
        return Pose(C=pose.C.copy(), t=t1 + self.p_bar)


class _LocalStepKernel:
    """The constant arguments of ``kernels.wahba_fused.local_certify_wahba`` for one
    ``SolverCore`` (its constraint set, certificate frame and thresholds), packed once."""

    def __init__(self, core: SolverCore):
        self.core = core
        cert, thr = core.certifier, core.config.thresholds
        arrays = cert.step_arrays()
        judge = cert.judge
        if arrays is None or cert.constraints.n != 13:  # no frame: the local solve only
            frame = (np.zeros((1, 1)),) * 5 + (np.zeros((1, 1)), np.zeros((1, 0)))
            h_target, norm0, h_index = judge.h_target, cert.constraints.norms[0], judge.h_index
            mats_rows, mats_flat = judge.mats_rows, judge.mats_flat
            self.has_frame = False
        else:
            frame, mats_rows, mats_flat, h_target, norm0, h_index = arrays
            self.has_frame = True
        self.arrays = tuple(
            np.ascontiguousarray(a, dtype=float) for a in (*frame, mats_rows, mats_flat)
        )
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
        params[_kf.P_FRAME_STEPS] = FRAME_NEWTON_STEPS if self.has_frame else -1
        params[_kf.P_Z_RADIUS] = Z_RADIUS
        params[_kf.P_RDG_MAX], params[_kf.P_EPS_MAX] = thr.rdg_max, thr.eps_max
        params[_kf.P_RDG_FLOOR] = thr.rdg_floor_rel
        params[_kf.P_ROUND] = radius.ROUNDOFF_TOL
        params[_kf.P_FEAS] = thr.feasibility_tol
        # the judge's round-off terms (``sdp.judge.judgement`` with ``_Conditioned.cost_roundoff``)
        params[_kf.P_GAMMA_DATA], params[_kf.P_SIGMA_MARGIN] = _GAMMA_8, _ONE_GAMMA_8
        params[_kf.P_ONE_GAMMA_4], params[_kf.P_GAMMA_BACK] = _ONE_GAMMA_4, _GAMMA_16
        params[_kf.P_H_MARGIN] = h_margin(mats_flat.shape[0])
        self.params = params
        self.method = (CertificateMethod.LEAST_SQUARES, CertificateMethod.FAMILY_NEWTON)
        self._layouts: dict[int, dict] = {}
        self._nc = int(mats_flat.shape[0])

    def layout(self, count: int) -> dict:
        """``kernels.wahba_fused.layout`` of this kernel's results with ``count`` rows."""
        lay = self._layouts.get(count)
        if lay is None:
            lay = self._layouts[count] = _kf.layout(self._nc, count)
        return lay


_CLOSED_FORM_ERRORS = {
    1: "weights must be positive definite",
    2: "landmarks are collinear; rotation is not determined",
}
_EYE3, _ZERO3, _ONE = np.eye(3), np.zeros(3), np.ones(1)  # kernel inputs: writeable layout
_C0_AT_SOLUTION, _T0_AT_SOLUTION = np.eye(3), np.zeros(3)
for _a in (_C0_AT_SOLUTION, _T0_AT_SOLUTION):
    _a.flags.writeable = False  # shared by every estimate (never a start): never written


class _WahbaAdapter:
    """ProblemAdapter of core.py on the conditioned Q'' (13x13 only). ``Q`` follows the shift of
    the conditioning: :meth:`local_step` re-centres it on its solution (returned with t = 0).
    ``cond`` is None until :meth:`local_step` (the compiled call conditions the data itself)."""

    def __init__(
        self,
        lifter: WahbaLifter,
        cond: _Conditioned | None,
        checked: _Checked | None = None,
        kernel: _LocalStepKernel | None = None,
    ):
        self.lifter, self._cond, self.checked, self.kernel = lifter, cond, checked, kernel
        self._bound_consts: tuple[float, float] | None = None
        self._bound_Q: np.ndarray | None = None
        self.step_info: tuple | None = None  # (nums, cov) of the step's last frame candidate

    @property
    def cond(self) -> _Conditioned:
        if self._cond is None:
            raise RuntimeError("the Wahba conditioning is set by local_step")
        return self._cond

    @property
    def Q(self) -> np.ndarray:
        return self.cond.Q

    def local_step(self, init: Pose | None) -> LocalStep:
        """``kernels.wahba_fused.local_certify_wahba``: conditioning, Newton from ``init`` (in
        original units) or from each initial guess (the lowest cost kept), re-centring (the
        solution has t = 0) and the rotation-frame candidates at the solution."""
        ck, k = self.checked, self.kernel
        if ck is None or k is None:
            raise RuntimeError("local_step needs the validated data and the step kernel")
        params = k.params.copy()
        params[_kf.P_SCALE], params[_kf.P_RANK] = ck.scale, ck.rank
        params[_kf.P_BOTH] = 1.0 if ck.n < BOTH_STARTS_BELOW else 0.0
        params[_kf.P_GAMMA_Q] = _gamma_q(ck.n)
        C_i, t_i = _EYE3, _ZERO3
        if init is not None:  # _Conditioned.to_conditioned before the shift
            params[_kf.P_HAS_INIT] = 1.0
            C_i = np.ascontiguousarray(init.C, dtype=float)
            t_i = np.ascontiguousarray((init.t - init.C @ ck.mbar) / ck.scale, dtype=float)
        code, count, buf = _kf.local_certify_wahba(
            ck.mc, ck.p, ck.W, ck.mbar, params, C_i, t_i, *k.arrays, *ck.raw
        )
        lay = k.layout(count)  # (start, stop, shape) in the packed results (``_kf.layout``)
        a, b, _ = lay["nums"]
        nums = buf[a:b]
        if code == _kf.CLOSED_FORM:
            raise InvalidMeasurement(_CLOSED_FORM_ERRORS[int(nums[_kf.N_CLOSED])])
        a, b, _ = lay["C"]
        C = buf[a:b].reshape(3, 3)
        p_bar = nums[_kf.N_PBAR : _kf.N_PBAR + 3].copy()
        a, b, _ = lay["Q"]
        self._cond = _Conditioned.at_solution(
            ck, p_bar, buf[a:b].reshape(13, 13), float(nums[_kf.N_SIGMA])
        )
        theta = Pose(C=C, t=np.zeros(3))
        x = np.concatenate((C.T.reshape(9), _ZERO3, _ONE))  # self.lift(theta): t = 0
        if not k.has_frame or code not in _kf.FRAME_COMPLETE:
            return LocalStep(theta, x)

        def view(name: str) -> np.ndarray:
            start, stop, shape = lay[name]
            return buf[start:stop].reshape(shape)

        rows, ys, hs = view("rows"), view("ys"), view("hs")
        if (
            code == _kf.OK
            and rows[-1, _kf.T_CERTIFIED] > 0.0
            and not any(rows[:, _kf.T_INCONSISTENT].tolist())  # ndarray.any: NaN counts too
        ):  # the step judged its candidate by the judge's rule: published as it is
            cert = self._step_certificate(nums, rows, ys, hs)
            if cert is not None:
                self.step_info = (nums, view("cov"))
                return LocalStep(theta, x, None, cert)
            return LocalStep(theta, x)  # in doubt: the general route, from its start
        evaluated = None
        if code in _kf.FRAME_COMPLETE:
            Qn, Qnx, MX = view("Qn"), view("Qnx"), view("MX")
            q_scale, cost_n, B, lifted, max_viol = nums[:5].tolist()
            evaluated = Evaluated(
                k.core.certifier.judge,
                q_scale,
                Qn,
                Qnx,
                cost_n,
                MX,
                max_viol,
                B,
                rows,
                ys,
                hs,
                "frame",
                stopped=code == _kf.OK,
                lifted=lifted if code == _kf.OK else None,
            )
        return LocalStep(theta, x, evaluated)

    def _step_certificate(self, nums, rows, ys, hs) -> Certificate | None:
        """The :class:`Certificate` of the step's last candidate, which the judge's rule
        certified in the compiled call, published from its packed row (``sdp.judge.Judge.
        publish``). The rule is asked once more here on the row's numbers with this
        estimator's thresholds and round-off terms (``sdp.judge.judgement``, one compiled
        call): None (the general route decides, from the start) unless it certifies with the
        same numbers and the row's multipliers give its rho and scale_h."""
        k = self.kernel
        if k is None:
            raise RuntimeError("the step certificate needs the step kernel")
        judge = k.core.certifier.judge
        q_scale, cost_n, B, lifted = nums[:4].tolist()
        row = rows[-1].tolist()
        y = ys[-1]
        scale_h, rho = h_scale(y), float(y[0] / judge.norm0)
        if scale_h != row[_kf.T_SCALE_H] or rho != row[4]:
            return None
        verdict = _judge.judgement(  # the module's name: a test may patch the judge
            cost_n,
            row[1],
            rho,
            row[3],
            row[5],
            B,
            None,
            scale_h,
            self.cost_roundoff(),
            q_scale,
            judge.thresholds,
        )
        lower, gap, inconsistent, certified, cost_up, allow = verdict
        if not certified or inconsistent:
            return None
        expect = (row[_kf.T_LOWER], row[_kf.T_RDG], row[_kf.T_COST_UP], row[_kf.T_ALLOW])
        if (lower, gap, cost_up, allow) != expect:
            return None
        cert = judge.publish(
            True,
            False,
            row[3],
            row[1],
            row[2],
            y,
            hs[-1],
            lower,
            gap,
            k.method[row[0] > 0.5],
            cost_up,
            allow,
            scale_h,
            q_scale,
            cost_n,
            B,
            lifted,
        )
        cert.from_step = True
        return cert

    def cost_roundoff(self) -> CostRoundoff:
        """Forward error of building :attr:`Q` (the conditioned, shifted cost matrix) from the
        data as stored (``problems.wahba.wahba_cost_roundoff``; docs/certificate-radius.md)."""
        return self.cond.cost_roundoff()

    def refine(self, pose: Pose) -> Pose:
        C, t, _, _, _ = gauss_newton_wahba_q(self.cond.Q, pose.C, pose.t)
        return Pose(C=C, t=t)

    def lift(self, pose: Pose) -> np.ndarray:
        return np.concatenate((pose.C.T.reshape(9), pose.t, _ONE))

    def theta_from_x(self, x) -> Pose:
        return self.lifter.theta_from_x(x)

    def radius_units(self, lifted_radius: float, x) -> tuple[float, float]:
        """Lifted radius R -> (metres, degrees) (docs/certificate-radius.md, "Wahba"): |dC|_F <= R
        bounds the angle through |dC|_F = 2 sqrt(2) sin(theta/2); the camera position
        p = s C^T u + m_bar (u = t'' - p_bar) moves by <= s (|du| + |dC| |u|) <= s R sqrt(1+|u|^2)."""
        u = np.asarray(x, dtype=float)[9:12] - self.cond.p_bar
        return wahba_radius_units(self.cond.scale, u, lifted_radius)

    def x_norm_sq_bound(self, cost_upper: float) -> float:
        """|x*|^2 = |C|_F^2 + |t*|^2 + 1 <= 4 + (sqrt(f_hat / lambda_min(sum W)) + |t_C|max)^2,
        since for fixed C the cost is >= (t - t_C)^T (sum W) (t - t_C) and
        t_C = M vec(C) - t_0 with |vec(C)| = sqrt(3), so |t_C| <= |M|_2 sqrt(3) + |t_0|.
        From Q: sum W = Q_tt, M = -Q_tt^-1 Q_tc, t_0 = Q_tt^-1 Q_th (O(1), once per shift)."""
        Q = self.cond.Q
        if self._bound_Q is not Q:
            ok, wsum_min, t_c = _kw.norm_bound_constants(Q)
            if not ok:
                raise np.linalg.LinAlgError("sum of the weights is not positive definite")
            self._bound_consts, self._bound_Q = (float(wsum_min), float(t_c)), Q
        if self._bound_consts is None:  # set together with _bound_Q above
            raise RuntimeError("bound constants missing")
        wsum_min, t_c = self._bound_consts
        t_max = math.sqrt(max(cost_upper, 0.0) / wsum_min) + t_c
        return 4.0 + t_max**2


class WahbaEstimator:
    """``estimate(WahbaMeasurements, init=None) -> Estimate``; never raises on bad data."""

    def __init__(
        self, config: EstimatorConfig | None = None, provider: ConstraintProvider | None = None
    ):
        self.config = config or EstimatorConfig()
        self.lifter = WahbaLifter()
        self.provider = provider or make_provider(self.config, self.lifter)
        self._core: SolverCore | None = None
        self._step: _LocalStepKernel | None = None
        if not self.provider.depends_on_parameters:
            self._core = self._build_core(None)
            self._step = _LocalStepKernel(self._core)

    @property
    def min_measurements(self) -> int:
        return self.config.min_measurements or DEFAULT_MIN_LANDMARKS

    def _build_core(self, parameters) -> SolverCore:
        As = checked_constraints(self.provider, self.lifter, parameters)
        return SolverCore(self.lifter.get_A0(), As, self.config, frame=RotationFrame.detect)

    def estimate_many(self, measurements, inits=None, stamps=None) -> list[Estimate]:
        """One :meth:`estimate` per WahbaMeasurements (``estimators.batch.estimate_many``)."""
        return estimate_many(self.estimate, measurements, inits, stamps)

    def estimate(
        self, meas: WahbaMeasurements, init: Pose | None = None, stamp: float | None = None
    ) -> Estimate:
        t_start = time.perf_counter()
        n = len(meas) if meas is not None else 0
        try:
            checked = _Checked(meas, self.min_measurements)
        except InvalidMeasurement as exc:
            return Estimate(
                status=Status.INVALID_INPUT,
                reason=str(exc),
                n_measurements=n,
                stamp=stamp,
                method=Method(self.config.strategy),
            )
        step: list = []  # (cost, span bound) when the local step computed them at est.pose
        est = run_guarded(
            lambda: self._estimate(meas, checked, init, t_start, step),
            self.config,
            n,
            stamp,
            t_start,
        )
        if est.pose is not None:
            # evaluated directly at the published pose from the raw data, not as x^T Q x of
            # the conditioned Q (docs/certificate-radius.md, "Published cost"; one call,
            # ``kernels.roundoff.wahba_cost``, in the local step's call when it gave the pose)
            bound = None
            if step:
                est.cost, bound = step[0], step[1]
            else:
                m, W = checked.raw
                C, t = est.pose.C, est.pose.t
                est.cost = float(
                    _kro.wahba_cost(
                        m,
                        checked.p,
                        W,
                        np.ascontiguousarray(C, dtype=float),
                        np.ascontiguousarray(t, dtype=float),
                    )
                )
            if est.certified:
                span = weight_span(checked.W, self.config.thresholds.max_weight_span, bound)
                weight_span_verdict(est, span, self.config.thresholds)
        if checked.note:
            est.reason = f"{checked.note}; {est.reason}" if est.reason else checked.note
        return est

    @staticmethod
    def _information(H, cond: _Conditioned, pose: Pose):
        """(covariance or None, why-not text, observable) from the Fisher information L^T H L
        (paper 001 Lemma 1). Observable: lambda_min / lambda_max >= OBSERVABILITY_RCOND of the
        information in conditioned units (positions scaled by 1/s)."""
        ev_c, w, cov = _kw.information(
            np.ascontiguousarray(H, dtype=float), pose.C, pose.t, cond.mbar, cond.scale
        )
        why, observable = information_verdict(
            float(ev_c[0]), float(ev_c[-1]), bool(np.all(np.isfinite(w))), float(w[0]), float(w[-1])
        )
        if why:
            return None, why, observable
        return cov, "", observable

    def _estimate(
        self,
        meas: WahbaMeasurements,
        checked: _Checked,
        init: Pose | None,
        t_start: float,
        published: list | None = None,
    ) -> Estimate:
        """``published`` receives (cost, weight span bound) at the returned pose when the
        compiled local step computed them (its certificate was published as it is)."""
        t0 = time.perf_counter()
        core, step = self._core, self._step
        if core is None:
            core = self._build_core({"landmarks": meas.landmarks})
        if step is None or step.core is not core:
            step = _LocalStepKernel(core)
        if self.config.strategy == "sdp":
            prob = _WahbaAdapter(self.lifter, _Conditioned(meas, checked, shift="closed_form"))
            init_c = prob.cond.to_conditioned(init) if init is not None else None
        else:  # local_step conditions in its compiled call (init in original units)
            prob, init_c = _WahbaAdapter(self.lifter, None, checked, step), init
        timings = {"condition": (time.perf_counter() - t0) * 1e3}
        res: CoreResult = core.run(prob, init_c, t_start)
        timings.update(res.timings)
        if res.status == Status.SOLVER_ERROR or res.theta is None:
            return Estimate(
                status=Status.SOLVER_ERROR, reason=res.reason, method=res.method, timings=timings
            )
        cond = prob.cond
        step_info = prob.step_info if res.from_step else None
        if step_info is not None:  # the step's own pose in original units (to_original)
            nums = step_info[0]
            pose = Pose(C=res.theta.C, t=nums[_kf.N_T : _kf.N_T + 3].copy())
            if published is not None:
                span = nums[_kf.N_SPAN : _kf.N_SPAN + 2].tolist()
                published[:] = (float(nums[_kf.N_COST]), (span[0], span[1]))
        else:
            pose = cond.to_original(res.theta)
        est = Estimate(
            status=res.status,
            certified=res.certified,
            method=res.method,
            pose=pose,
            position=pose.position,
            svr=res.svr,
            rdg=res.rdg,
            cost=res.cost,
            dual_cost=res.dual_cost,
            reason=res.reason,
            timings=timings,
            radius_pos_m=res.radius_pos_m,
            radius_rot_deg=res.radius_rot_deg,
        )
        t0 = time.perf_counter()
        top_variance = None
        if step_info is not None:  # computed with this certificate's H
            nums, cov = step_info
            ev_c0, ev_c5, w0, w5, w_finite, top_variance = nums[5:11].tolist()
            why, observable = information_verdict(ev_c0, ev_c5, w_finite > 0.0, w0, w5)
        elif res.H is None:
            cov, why, observable = None, "", False
        else:
            cov, why, observable = self._information(res.H, cond, pose)
        finish_estimate(
            est,
            cov,
            why,
            observable,
            _near_collinear(checked),
            self.config.thresholds,
            top_variance,
        )
        timings["covariance"] = (time.perf_counter() - t0) * 1e3
        return est
