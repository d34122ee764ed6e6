"""Strategy logic shared by the Wahba and range-only estimators (problem-agnostic).

A :class:`ProblemAdapter` supplies the conditioned cost matrix, a local solver, a Gauss-Newton
refinement, lifting/extraction and a bound ``B >= |x*|^2`` on the lifted global minimiser (used by
the sound lower bound of ``sdp.result.certified_lower_bound``).

- ``local_certify``: the problem's local step (``ProblemAdapter.local_step``: one compiled call
  that solves locally and, where the problem has a compiled certificate step, evaluates the
  first candidate multipliers at the solution) -> ``Certifier.certify`` (the one judge of those
  candidates and, when none certifies, of the other sources, eps-SDP included) -> if not
  certified and ``sdp_fallback``: the ``sdp`` strategy. One route: every pose walks it.
- ``sdp``: fast dual SDP -> extract x from the homogenising column -> project onto the feasible set
  -> (optional) Gauss-Newton polish -> true cost of that feasible candidate vs. the SDP's certified
  lower bound. Certified iff ``RDG <= rdg_max`` (and the radius test); SVR is reported only. If
  the SDP's own multipliers do not give a tight enough bound (solver accuracy), the polished
  candidate is also certified by the least-squares certificate (which is sound on its own).

Both strategies then require the certificate radius (docs/certificate-radius.md) to be below
``radius_pos_max_m`` / ``radius_rot_max_deg`` (``sdp.judge.radius_verdict``), and report
"constraints are wrong" (``solver_error``) when the lower bound exceeds the feasible cost beyond
round-off. Every rule is the one judge's (``sdp.judge``); this module only orders the steps.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from autotight_ros.errors import AutotightError
from autotight_ros.sdp.candidates import Evaluated
from autotight_ros.sdp.certificate import Certifier
from autotight_ros.sdp.conditioning import ConstraintSet
from autotight_ros.sdp.fast import FastSdpSolver
from autotight_ros.sdp.judge import Certificate, radius_verdict, rank_one_svr
from autotight_ros.types import Estimate, InvalidMeasurement, Method, Status, Strategy


class BudgetExceeded(AutotightError, RuntimeError):
    """The optional max_solve_ms budget ran out."""


def run_guarded(solve, config, n: int, stamp, t_start: float) -> Estimate:
    """Run ``solve() -> Estimate`` and never raise: bad data becomes ``invalid_input``, a numerical
    failure or an exhausted ``max_solve_ms`` budget ``solver_error`` (reason given); then fill in
    the measurement count, stamp and total time, and enforce the budget on the finished estimate."""
    try:
        est = solve()
    except InvalidMeasurement as exc:
        est = Estimate(status=Status.INVALID_INPUT, reason=str(exc), method=Method(config.strategy))
    except BudgetExceeded as exc:
        est = Estimate(status=Status.SOLVER_ERROR, reason=str(exc), method=Method(config.strategy))
    except (np.linalg.LinAlgError, ValueError, ArithmeticError, RuntimeError) as exc:
        est = Estimate(
            status=Status.SOLVER_ERROR,
            reason=f"{type(exc).__name__}: {exc}",
            method=Method(config.strategy),
        )
    est.n_measurements, est.stamp = n, stamp
    est.timings["total"] = (time.perf_counter() - t_start) * 1e3
    if config.max_solve_ms is not None and est.ok and est.timings["total"] > config.max_solve_ms:
        est.status, est.certified = Status.SOLVER_ERROR, False
        est.reason = f"time budget of {config.max_solve_ms} ms exceeded"
    return est


@dataclass
class LocalStep:
    """A local solution ``theta``, its lift ``x`` and what the step's compiled call already
    evaluated for its certificate (``sdp.candidates.Evaluated``; None: nothing), or the
    certificate itself when the call judged its own candidate by the judge's rule and certified
    it (``certificate``, ``sdp.judge.Judge.publish``: the certifier is not asked again)."""

    theta: Any
    x: np.ndarray
    evaluated: Evaluated | None = None
    certificate: Certificate | None = None


@runtime_checkable
class ProblemAdapter(Protocol):
    """Problem-specific hooks the strategies call (conditioned coordinates throughout)."""

    @property
    def Q(self) -> np.ndarray:
        """The conditioned cost matrix (after :meth:`local_step`: at its solution)."""

    def local_step(self, init) -> LocalStep:
        """Local minimiser from ``init`` (None: the problem's default start), with its lift."""

    def refine(self, theta) -> Any:
        """Gauss-Newton polish of a feasible ``theta``."""

    def lift(self, theta) -> np.ndarray:
        """The lifted vector ``x(theta)``."""

    def theta_from_x(self, x) -> Any:
        """Feasible ``theta`` extracted (projected) from a lifted vector."""

    def x_norm_sq_bound(self, cost_upper: float) -> float:
        """``B >= |x*|^2`` of any global minimiser with cost at most ``cost_upper``."""

    def radius_units(self, lifted_radius: float, x) -> tuple[float, float]:
        """(metres, degrees) of a lifted certificate radius (docs/certificate-radius.md)."""


@dataclass
class CoreResult:
    theta: Any = None
    certified: bool = False
    method: str = ""  # a Method once set
    svr: float = float("nan")
    rdg: float = float("nan")
    cost: float = float("nan")
    dual_cost: float = float("nan")
    H: np.ndarray | None = None
    reason: str = ""
    status: Status = Status.NOT_CERTIFIED
    timings: dict = field(default_factory=dict)
    fast_certificate: bool = False
    radius_pos_m: float = float("inf")  # any global optimum lies within this of the estimate
    radius_rot_deg: float = float("inf")  # (docs/certificate-radius.md); inf: nothing proved
    from_step: bool = False  # the certificate is the local step's own last candidate


CONSTRAINTS_WRONG = "constraints are wrong"


def cost_roundoff_of(prob) -> Any:
    """The forward error of building the adapter's Q (``problems.base.CostRoundoff``), or None
    for an adapter that does not state it (its Q is then taken as exact)."""
    fn = getattr(prob, "cost_roundoff", None)
    return fn() if callable(fn) else None


def local_certify_verdict(out: CoreResult, prob, theta, x, cert, thresholds) -> CoreResult:
    """The ``local_certify`` decision on a certificate of the local solution ``theta`` (lift
    ``x``): constraints wrong (``solver_error``), else certified iff the certificate certifies
    and the radius is within the thresholds (``radius_verdict``); fills ``out``."""
    out.theta, out.cost, out.dual_cost, out.rdg, out.H = (
        theta,
        cert.cost,
        cert.dual_cost,
        cert.rdg,
        cert.H,
    )
    out.from_step = cert.from_step
    if cert.inconsistent:
        out.status = Status.SOLVER_ERROR
        out.reason = (
            cert.reason
            if cert.reason.startswith(CONSTRAINTS_WRONG)
            else (f"{CONSTRAINTS_WRONG}: {cert.reason}")
        )
        return out
    out.radius_pos_m, out.radius_rot_deg, why = radius_verdict(prob, cert.radius, x, thresholds)
    if cert.certified and why:
        cert.certified, cert.reason = False, why
    if cert.certified:
        out.certified, out.status, out.fast_certificate = True, Status.CERTIFIED, True
        out.method = Method.local(cert.method)
        out.svr = rank_one_svr(cert.second_eig, thresholds)
        return out
    out.reason = f"local solution: {cert.reason}"
    return out


class SolverCore:
    """SDP solver and certifier for one constraint set, reused across poses."""

    def __init__(self, A0, As, config, frame=None):
        """``frame``: the problem's certificate-frame detector, handed to the Certifier."""
        self.config = config
        self.constraints = ConstraintSet.build(A0, As)  # once, shared by solver and certifier
        self.sdp = FastSdpSolver(A0, As, config.sdp, constraints=self.constraints)
        self.certifier = Certifier(
            A0, As, config.thresholds, config.sdp, frame=frame, constraints=self.constraints
        )

    # ------------------------------------------------------------------ budget
    def _remaining_s(self, t_start: float) -> float | None:
        if self.config.max_solve_ms is None:
            return None
        left = self.config.max_solve_ms / 1e3 - (time.perf_counter() - t_start)
        if left <= 0:
            raise BudgetExceeded(f"time budget of {self.config.max_solve_ms} ms exceeded")
        return left

    # ------------------------------------------------------------------ strategies
    def run(self, prob: ProblemAdapter, init, t_start: float) -> CoreResult:
        if self.config.strategy == Strategy.SDP:
            return self.run_sdp(prob, t_start, CoreResult())
        return self.run_local_certify(prob, init, t_start)

    def run_local_certify(self, prob, init, t_start) -> CoreResult:
        """local step -> certificate -> verdict (-> ``sdp`` fallback): each stage once."""
        out = CoreResult(method=Method.LOCAL_CERTIFY)
        t0 = time.perf_counter()
        step = prob.local_step(init)
        out.timings["local"] = (time.perf_counter() - t0) * 1e3
        self._remaining_s(t_start)
        t0 = time.perf_counter()
        x, cert = step.x, step.certificate
        if cert is None:  # the general route: the candidate sources, each trial judged
            Q = prob.Q
            # B >= |x*|^2 (the round-off allowance, a negative eigenvalue): evaluated lazily
            cert = self.certifier.certify(
                Q,
                x,
                lambda: prob.x_norm_sq_bound(float(x @ Q @ x)),
                use_sdp=self.config.certificate_sdp,
                x_is_lift=True,
                evaluated=step.evaluated,
                cost_roundoff=cost_roundoff_of(prob),
            )
        out.timings["certify"] = (time.perf_counter() - t0) * 1e3
        local_certify_verdict(out, prob, step.theta, x, cert, self.config.thresholds)
        if out.certified or out.status == Status.SOLVER_ERROR:
            return out
        if not self.config.sdp_fallback:
            return out
        self._remaining_s(t_start)
        sdp_out = self.run_sdp(prob, t_start, CoreResult(timings=dict(out.timings)))
        sdp_out.method = Method.SDP_FALLBACK
        if (
            not sdp_out.certified
            and sdp_out.status == Status.NOT_CERTIFIED
            and out.cost < sdp_out.cost
        ):
            # keep the better (uncertified) candidate
            sdp_out.theta, sdp_out.cost = out.theta, out.cost
        if not sdp_out.certified:
            sdp_out.reason = f"{out.reason}; {sdp_out.reason}"
        return sdp_out

    def run_sdp(self, prob, t_start, out: CoreResult) -> CoreResult:
        out.method = out.method or Method.SDP
        t0 = time.perf_counter()
        res = self.sdp.solve(prob.Q, time_limit_s=self._remaining_s(t_start))
        out.timings["sdp"] = (time.perf_counter() - t0) * 1e3
        if not res.ok or res.x is None:
            out.status = Status.SOLVER_ERROR
            out.reason = f"SDP solver status {res.status}"
            return out
        t0 = time.perf_counter()
        theta = prob.theta_from_x(res.x)
        if self.config.refine_sdp_solution:
            theta = prob.refine(theta)
        x = prob.lift(theta)
        f = float(x @ prob.Q @ x)
        bound = prob.x_norm_sq_bound(f)
        cr = cost_roundoff_of(prob)
        # the sound bound of the SDP's own multipliers with the round-off allowance, and the
        # radius proof with the same H; a bound above the feasible cost beyond round-off means
        # the constraints are wrong
        lower, gap, lifted, inconsistent = self.certifier.judge.sdp_bound(
            prob.Q, x, res.rho, res.lam, bound, cr
        )
        out.theta, out.svr, out.cost, out.dual_cost, out.rdg, out.H = (
            theta,
            res.svr,
            f,
            lower,
            gap,
            res.H,
        )
        thr = self.config.thresholds
        why = radius_verdict(prob, lifted, x, thr)[2]
        if (gap > thr.rdg_max or why) and not inconsistent:
            # solver round-off (H slightly indefinite, H x != 0): repair the SDP's multipliers;
            # any valid multipliers prove both the bound and a radius, so the better one is kept
            cert = self.certifier.certify(
                prob.Q,
                x,
                bound,
                use_sdp=False,
                multipliers=(res.rho, res.lam),
                x_is_lift=True,
                cost_roundoff=cr,
            )
            inconsistent = inconsistent or cert.inconsistent
            if cert.certified:
                out.dual_cost, out.rdg, out.H = cert.dual_cost, cert.rdg, cert.H
                gap, lifted = cert.rdg, min(lifted, cert.radius)
        # the sound certificate (gap + radius) alone decides; SVR is reported, not a gate
        # (docs/trust.md: the proof does not use it)
        out.certified = bool(gap <= thr.rdg_max)
        out.radius_pos_m, out.radius_rot_deg, why = radius_verdict(prob, lifted, x, thr)
        out.timings["extract"] = (time.perf_counter() - t0) * 1e3
        if inconsistent:
            out.certified, out.status = False, Status.SOLVER_ERROR
            out.reason = (
                f"{CONSTRAINTS_WRONG}: the SDP's lower bound {lower:.6g} is above the "
                f"feasible cost {f:.6g} beyond round-off, or a constraint is violated "
                "by the lift of a valid pose"
            )
            return out
        if out.certified and why:
            out.certified = False
            out.reason = why
        out.status = Status.CERTIFIED if out.certified else Status.NOT_CERTIFIED
        if not out.certified and not out.reason:
            out.reason = (
                f"SDP not tight: SVR {res.svr:.3g} (reported, not a gate), "
                f"RDG {gap:.3g} (max {thr.rdg_max:g})"
            )
        return out
