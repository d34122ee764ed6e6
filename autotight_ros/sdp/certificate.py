"""Optimality certificate of a candidate x_hat (paper 000 eq 9; paper 000 VII-C).

A candidate is globally optimal if multipliers (rho, lam) give ``H(rho, lam) x_hat = 0`` and
``H >= 0``. :class:`Certifier` asks the candidate sources of ``sdp.candidates`` (one interface)
in a fixed order and has every multiplier vector judged by ``sdp.judge`` (one judge: gap test,
bound, round-off / inconsistency, radius). The sources:

1. ``least_squares`` (fast path, no SDP): the min-norm least-squares solution of the linear system
   ``H(rho, lam) x_hat = 0``, i.e. ``[A0 x_hat, A_1 x_hat, ...] y = -Q x_hat``.
2. ``family_newton`` (no SDP, only with redundant constraints): a few barrier-Newton steps over the
   affine family of multipliers solving (1), see ``multiplier_search.py``.

With a problem-specific certificate frame passed to the :class:`Certifier` (Wahba:
``problems/wahba_frame.py`` ``RotationFrame``, detected once per constraint set) both candidates
are first computed in a canonical frame whose pseudo-inverse, null space and family directions are
precomputed (no per-pose QR/SVD, a 9x9 instead of a 12x12 eigen-decomposition); they are mapped
back and evaluated exactly like the others, and the general path runs whenever none of them
certifies.
3. ``eps_sdp`` (optional): the epsilon-relaxed feasibility SDP of paper 000 VII-C,
   ``min eps s.t. |H x_hat| <= eps 1, H >= 0``, searched over the whole affine family of
   multipliers (only useful when they are not unique, i.e. with redundant constraints).

Soundness does not rest on either stage being exact: whatever multipliers they return, the bound
``f* >= -rho - max(0, -lambda_min(H)) B`` (``B >= |x*|^2``, see ``result.certified_lower_bound``)
is a valid lower bound on the QCQP optimum, and the candidate (which must be feasible, its true
cost ``q_hat = x_hat^T Q x_hat``) is certified only if ``(q_hat - bound) / max(|q_hat|, floor) <=
rdg_max`` and ``|H x_hat|_inf <= eps_max`` (both on the problem scaled to ``||Q||_F = 1``).
A local minimum has a gap of the order of its excess cost and is therefore never certified.

Every certificate also carries ``radius``, a proven bound on the distance from x_hat to
every global optimum (sdp/radius.py, docs/certificate-radius.md); the estimators certify only when
it is small (a low-cost local minimum can pass the gap test, never the radius). A lower bound
above the feasible cost beyond round-off, or a constraint violated by the lift of a valid state
(``x_is_lift``), sets ``inconsistent``: the constraint set is wrong, never certified.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from autotight_ros.kernels import certificate as _kc
from autotight_ros.problems.base import CostRoundoff
from autotight_ros.sdp.candidates import (
    FRAME_NEWTON_STEPS,
    QR_MIN_RATIO,
    CandidateSource,
    Context,
    EpsSdpMultipliers,
    Evaluated,
    EvaluatedCandidates,
    FrameMultipliers,
    LocalMultipliers,
    RepairedMultipliers,
)
from autotight_ros.sdp.conditioning import ConstraintSet, as_dense
from autotight_ros.sdp.judge import BoundSource, Certificate, Judge, LazyBound, Trial, trial_verdict
from autotight_ros.sdp.multiplier_search import NULL_RTOL
from autotight_ros.sdp.settings import SdpSettings, TightnessThresholds
from autotight_ros.types import CertificateMethod

__all__ = [
    "Certificate",
    "Certifier",
    "FRAME_NEWTON_STEPS",
    "QR_MIN_RATIO",
    "certify",
    "trial_verdict",
]


class Certifier:
    """Certifies candidates for one constraint set (conditioning precomputed once): the
    candidate sources (``sdp.candidates``) in order, each multiplier vector judged by
    :attr:`judge` (``sdp.judge.Judge``)."""

    def __init__(
        self,
        A0,
        As,
        thresholds: TightnessThresholds | None = None,
        settings: SdpSettings | None = None,
        frame: Callable | None = None,
        constraints: ConstraintSet | None = None,
    ):
        """``frame``: optional ``detect(mats, b, lstsq_rcond, null_rtol) -> frame | None`` of the
        problem (e.g. ``problems.wahba_frame.RotationFrame.detect``); a frame supplies extra
        candidate multipliers, each evaluated with the sound bound like all others.
        ``constraints``: ``ConstraintSet.build(A0, As)`` when the caller built it already."""
        self.thresholds = thresholds or TightnessThresholds()
        self.settings = settings or SdpSettings()
        self.constraints = constraints if constraints is not None else ConstraintSet.build(A0, As)
        self.judge = Judge(self.constraints, self.thresholds)
        self.local = LocalMultipliers(self.constraints)
        self.eps_sdp = EpsSdpMultipliers(self.constraints, self.settings)
        m = len(self.constraints.mats)
        b = np.zeros(m)
        b[0] = self.judge.h_target
        self._frame = (
            frame(self.constraints.mats, b, self.local.lstsq_rcond, NULL_RTOL)
            if frame is not None
            else None
        )
        self.frame_source = FrameMultipliers(self._frame) if self._frame is not None else None

    # names kept for the tests and tools that read the stacked constraint data
    @property
    def h_index(self) -> int:
        return self.judge.h_index

    @property
    def _mats_flat(self) -> np.ndarray:
        return self.judge.mats_flat

    @property
    def _mats_rows(self) -> np.ndarray:
        return self.judge.mats_rows

    @property
    def _h_target(self) -> float:
        return self.judge.h_target

    def _min_norm_multipliers(self, MX, b):
        return self.local.min_norm_multipliers(MX, b)

    def _certificate_matrix(self, Qn, y) -> np.ndarray:
        return self.judge.certificate_matrix(Qn, y)

    def input_index(self, k: int) -> str:
        """Caller's name of conditioned constraint k (0 = A0, else index into As)."""
        return "A0" if k == 0 else str(int(self.constraints.kept[k - 1]))

    @property
    def has_redundancy(self) -> bool:
        """More multipliers than equations in H x = 0: the multipliers are not unique."""
        return self.local.has_redundancy

    def certify(
        self,
        Q,
        x_hat,
        x_norm_sq_bound: BoundSource = None,
        use_sdp: bool = True,
        multipliers: tuple | None = None,
        x_is_lift: bool = False,
        evaluated: Evaluated | None = None,
        cost_roundoff: CostRoundoff | None = None,
    ) -> Certificate:
        """Certificate of x_hat. ``x_norm_sq_bound``: ``B >= |x*|^2`` as a number, or a callable
        returning it (evaluated only if needed). ``multipliers=(rho, lam)`` (e.g. from an SDP
        solve with the same constraint set) are first repaired (``projected``); then the frame
        candidates, the min-norm solution and (with redundant constraints) the barrier-Newton
        family search; then, if asked and still uncertified, the eps-SDP. ``x_is_lift``: x_hat
        is the lift of a valid state, so a violated constraint means the constraint set is wrong
        (``inconsistent``), not merely that the candidate is infeasible. ``evaluated``: what a
        compiled local step already computed at x_hat (preamble, bound, the candidates of the
        frame or min-norm source), judged here like every other candidate. ``cost_roundoff``:
        the forward error of building Q (``problems.base.CostRoundoff``; None: Q is exact),
        which enters the lower bound, the gap and the radius (docs/certificate-radius.md)."""
        t0 = time.perf_counter()
        cons, thr, judge = self.constraints, self.thresholds, self.judge
        if evaluated is not None and evaluated.judge is not judge:
            evaluated = None  # computed for another constraint set: not this certifier's numbers
        if evaluated is None:
            Q = as_dense(Q)
        # else: the step's preamble holds Qn (symmetrised, normalised) and Q is not read again
        x = np.asarray(x_hat, dtype=float).reshape(-1)
        n = cons.n
        q_shape = Q.shape if isinstance(Q, np.ndarray) else np.shape(Q)
        if q_shape != (n, n) or len(x) != n:
            raise ValueError(f"Q {np.shape(Q)} / x_hat {x.shape} do not match dimension {n}")
        if evaluated is None:
            q_scale, Qn, Qnx, cost_n, MX, max_viol = _kc.preamble(
                np.ascontiguousarray(Q), np.ascontiguousarray(x), judge.mats_rows, judge.h_target
            )
        else:
            ev = evaluated
            q_scale, Qn, Qnx, cost_n, MX, max_viol = (
                ev.q_scale,
                ev.Qn,
                ev.Qnx,
                ev.cost_n,
                ev.MX,
                ev.max_viol,
            )
            if ev.bound is not None:
                x_norm_sq_bound = ev.bound
        if not math.isfinite(q_scale):
            raise ValueError("Q has non-finite entries")
        q_scale, cost_n, max_viol = float(q_scale), float(cost_n), float(max_viol)
        if not (max_viol <= thr.feasibility_tol and math.isfinite(cost_n)):
            return self._infeasible(x, q_scale, cost_n, max_viol, x_is_lift, t0)
        bound = LazyBound(x_norm_sq_bound)
        ctx = Context(judge, Qn, x, cost_n, MX, Qnx, bound, cost_roundoff, q_scale)
        sources: list[CandidateSource] = []
        if multipliers is not None:
            sources.append(RepairedMultipliers(judge.conditioned_multipliers(multipliers, q_scale)))
        step: EvaluatedCandidates | None = None
        if self.frame_source is not None:
            if evaluated is not None and evaluated.source == "frame":
                step = EvaluatedCandidates(evaluated, self.frame_source, False)
                sources.append(step)
            else:
                sources.append(self.frame_source)
        if evaluated is not None and evaluated.source == "local" and not self.has_redundancy:
            step = EvaluatedCandidates(evaluated, self.local, True)
            sources.append(step)
        else:
            sources.append(self.local)
        if use_sdp and self.has_redundancy:
            sources.append(self.eps_sdp)
        best: Trial | None = None
        for source in sources:
            if best is not None and best.certified:
                break
            cand = source.search(ctx)
            if cand is None or not (cand.certified or source.keeps_uncertified):
                continue
            if best is None or cand.certified or cand.rdg < best.rdg:
                best = cand
        assert best is not None  # LocalMultipliers always proposes
        if ctx.inconsistent is not None:  # any bound above a feasible cost: never certify
            best = ctx.inconsistent
        from_step = step is not None and best is step.last and evaluated is not None
        lifted = evaluated.lifted if (from_step and evaluated is not None) else None
        cert = judge.certificate(best, q_scale, cost_n, x, bound, lifted=lifted)
        cert.from_step = from_step
        cert.solve_ms = (time.perf_counter() - t0) * 1e3
        return cert

    def _infeasible(self, x, q_scale, cost_n, max_viol, x_is_lift, t0) -> Certificate:
        reason = f"candidate infeasible (max |x^T A x - b| = {max_viol:.2e})"
        wrong = bool(x_is_lift and math.isfinite(max_viol))
        if wrong:  # the lift of a valid state violates a constraint: the set is wrong
            k = int(np.argmax(np.abs(self.judge.violations(x))))
            reason = (
                f"constraints are wrong: constraint {self.input_index(k)}"
                f" is violated by the lift of a valid state ({max_viol:.2e})"
            )
        return Certificate(
            False,
            float("nan"),
            float("nan"),
            float("nan"),
            None,
            None,
            float("nan"),
            float("inf"),
            CertificateMethod.NONE,
            cost_n * q_scale,
            reason=reason,
            solve_ms=(time.perf_counter() - t0) * 1e3,
            inconsistent=wrong,
        )

    def step_arrays(self) -> tuple | None:
        """(frame kernel arrays, mats_rows, mats_flat, h_target, |A0|, h_index) for a compiled
        local step that evaluates the frame candidates in its call (``kernels.wahba_fused``),
        or None when this certifier has no frame."""
        if self._frame is None:
            return None
        judge = self.judge
        return (
            self._frame.kernel_arrays(),
            judge.mats_rows,
            judge.mats_flat,
            float(judge.h_target),
            float(self.constraints.norms[0]),
            judge.h_index,
        )

    def radius_of(self, Q, x_hat, rho: float, lam, bound) -> tuple[float, bool]:
        """(lifted radius, inconsistent) of multipliers (rho, lam) in the caller's units
        (``Judge.radius_of``)."""
        return self.judge.radius_of(Q, x_hat, rho, lam, bound)


def certify(
    Q,
    A0,
    As,
    x_hat,
    settings: SdpSettings | None = None,
    thresholds: TightnessThresholds | None = None,
    x_norm_sq_bound: float | None = None,
    use_sdp: bool = True,
) -> Certificate:
    """One-shot certificate of x_hat (see module docstring); builds a Certifier each call."""
    return Certifier(A0, As, thresholds, settings).certify(Q, x_hat, x_norm_sq_bound, use_sdp)
