"""The one judge of a certificate (paper 000 eq 9, VII-C; docs/certificate-radius.md).

Whatever produced a multiplier vector y (local multipliers, the SDP's dual, the eps-SDP, a
repair of the SDP's multipliers: ``sdp.candidates``), it is judged here, by the same rules:

- **gap test** (:func:`trial_verdict`): the sound lower bound ``f* >= -rho - max(0,
  -lambda_min(H)) B`` (``B >= |x*|^2``) and the relative gap to the feasible candidate's cost;
  certified iff ``rdg <= rdg_max`` and ``|H x|_inf <= eps_max``; a bound above the feasible cost
  beyond round-off (:meth:`Judge.roundoff`) means the constraints are wrong (``inconsistent``);
- **radius** (:meth:`Judge.lifted_radius`, :func:`radius_verdict`): the proven distance to every
  global optimum, certified only within ``radius_pos_max_m`` / ``radius_rot_max_deg``;
- **uniqueness** (:func:`rank_one_svr`): with H >= 0 of corank one the SDP solution is the
  unique rank-one x x^T.

The arithmetic is in ``kernels.certificate`` / ``kernels.radius`` (one implementation); every
route (``sdp.certificate.Certifier``, ``estimators.core.SolverCore``, the compiled Wahba and
range-only routes) calls these public functions and no other copy of the rules.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from autotight_ros.kernels import certificate as _kc
from autotight_ros.kernels import radius as _kr
from autotight_ros.linalg import lapack
from autotight_ros.problems.base import CostRoundoff, gamma
from autotight_ros.sdp import radius
from autotight_ros.sdp.conditioning import ConstraintSet, as_dense, q_scale_of
from autotight_ros.sdp.result import lower_bound_from_min_eig
from autotight_ros.sdp.settings import TightnessThresholds
from autotight_ros.types import CertificateMethod


@dataclass
class Certificate:
    certified: bool
    eps: float  # |H x_hat|_inf on the conditioned problem (paper 000 VII-C)
    min_eig: float  # lambda_min(H) on the conditioned problem
    rho: float
    lam: np.ndarray | None
    H: np.ndarray | None  # certificate matrix in the caller's units
    dual_cost: float  # certified lower bound on the optimum (caller's units)
    rdg: float  # (q_hat - dual_cost) / max(|q_hat|, floor)
    method: CertificateMethod
    cost: float = float("nan")  # q_hat = x_hat^T Q x_hat
    reason: str = ""
    solve_ms: float = float("nan")
    second_eig: float = float("nan")  # second-smallest eigenvalue of H (conditioned problem)
    radius: float = float("inf")  # |x* - x_hat| bound for every global optimum x* (lifted units,
    #                               sdp/radius.py, docs/certificate-radius.md)
    inconsistent: bool = False  # lower bound above the feasible cost: the constraints are wrong
    from_step: bool = False  # the compiled local step's own last candidate (its by-products,
    #                          e.g. the covariance, belong to this certificate)


@dataclass
class Trial:
    """One multiplier vector and what it proves (conditioned units)."""

    certified: bool
    eps: float
    min_eig: float
    second_eig: float
    y: np.ndarray
    Hn: np.ndarray
    lower_n: float
    rdg: float
    method: CertificateMethod
    inconsistent: bool = False
    cost_up_n: float = float("nan")  # f(x_hat) <= this (exact data; NaN: cost_n as computed)
    allowance_n: float = 0.0  # lower_n includes -allowance_n (round-off of H, its eigenvalues
    #                            and of building Q: Judge.roundoff_terms)
    scale_h: float = float("nan")  # 1 + sum |y_k| (NaN: not computed)


BoundSource = float | Callable[[], float | None] | None
_GAMMA_16 = gamma(16)  # the scaling back to the caller's units (allowance_terms)


@functools.lru_cache(maxsize=64)
def h_margin(m: int) -> float:
    """The summation-error margin of :func:`h_scale` for m multipliers
    (``kernels.certificate.h_margin`` of gamma_(m+1))."""
    return _kc.h_margin(gamma(m + 1))


def h_scale(y: np.ndarray) -> float:
    """An upper bound of ``scale_h = 1 + sum_k |y_k|`` of multipliers y (the round-off scale of
    H) whatever the summation order (``kernels.certificate.h_scale``: the sum times
    ``1 + 4 gamma_(m+1)``, Higham eq 4.4)."""
    return _kc.h_scale(y, h_margin(len(y)))


class LazyBound:
    """``B >= |x*|^2`` given as a number, None, or a zero-argument callable evaluated at most once
    and only when a certificate matrix has a negative eigenvalue (the only case that needs it)."""

    __slots__ = ("_fn", "_value", "_done")

    def __init__(self, src: BoundSource):
        self._fn: Callable[[], float | None] | None = src if callable(src) else None
        self._value: float | None = None if (callable(src) or src is None) else float(src)
        self._done = self._fn is None

    def __call__(self) -> float | None:
        if not self._done and self._fn is not None:
            value = self._fn()
            self._value, self._done = (None if value is None else float(value)), True
        return self._value


def trial_verdict(
    cost_n: float,
    min_eig: float,
    rho: float,
    eps: float,
    roundoff: float,
    bound: Callable[[], float | None],
    Hn: np.ndarray | None,
    thr: TightnessThresholds,
) -> tuple[float, float, bool, bool]:
    """(lower bound, rdg, inconsistent, certified) of one multiplier vector (conditioned units,
    ``||Qn||_F = 1``): ``f* >= -rho - max(0, -lambda_min) B`` (``bound()`` = B, asked only when
    lambda_min < 0; ``Hn`` only for the round-off scale without B), certified iff
    ``rdg <= rdg_max``, ``|H x|_inf <= eps_max`` and the bound is not above the feasible cost
    beyond ``roundoff``. The rule is ``kernels.certificate.gap_verdict`` (inside
    ``judge_trial``, which the fused Wahba kernel calls for its candidates)."""
    if min_eig >= 0.0:
        lower_n = -rho
    else:
        lower_n = lower_bound_from_min_eig(min_eig, rho, bound(), Hn)
    gap_rdg, inconsistent, certified = _kc.gap_verdict(
        float(cost_n),
        float(lower_n),
        float(eps),
        float(roundoff),
        float(thr.rdg_max),
        float(thr.eps_max),
        float(thr.rdg_floor_rel),
    )
    return lower_n, float(gap_rdg), bool(inconsistent), bool(certified)


def allowance_base(
    cost_roundoff: CostRoundoff | None, q_scale: float, cost_n: float, B: float
) -> tuple[float, float]:
    """``(cost_up0, allow0)`` of :func:`kernels.certificate.allowance`: the forward error of
    building Q (``cost_roundoff.terms``; None: Q exact, ``(cost_n, 0)``); without a finite B
    only an exact Q gives a bound (``(inf, inf)`` otherwise)."""
    if cost_roundoff is None:
        return cost_n, 0.0
    if not math.isfinite(B):
        return math.inf, math.inf
    return cost_roundoff.terms(q_scale, cost_n, B)


def allowance_terms(
    cost_roundoff: CostRoundoff | None,
    q_scale: float,
    cost_n: float,
    scale_h: float,
    B: float | None,
    lower_n: float,
) -> tuple[float, float]:
    """:meth:`Judge.roundoff_terms` for ``scale_h = 1 + sum |y_k|`` and a known B
    (``kernels.certificate.allowance``)."""
    Bf = math.inf if B is None else float(B)
    cu0, al0 = allowance_base(cost_roundoff, q_scale, cost_n, Bf)
    return _kc.allowance(scale_h, Bf, lower_n, cu0, al0, radius.ROUNDOFF_TOL, _GAMMA_16)


def judgement(
    cost_n: float,
    min_eig: float,
    rho: float,
    eps: float,
    roundoff: float,
    B: float | None,
    Hn: np.ndarray | None,
    scale_h: float,
    cost_roundoff: CostRoundoff | None,
    q_scale: float,
    thr: TightnessThresholds,
) -> tuple[float, float, bool, bool, float, float]:
    """``(lower_n, rdg, inconsistent, certified, cost_up_n, allowance_n)`` of one multiplier
    vector: the gap test of :func:`trial_verdict` with the round-off allowance
    (:func:`allowance_terms`, :func:`with_roundoff`) in one compiled call
    (``kernels.certificate.judge_trial``, the rule written once); ``Hn`` only for |H|_F when B
    is unknown and lambda_min < 0."""
    Bf = math.inf if B is None else float(B)
    h_norm = 0.0
    if min_eig < 0.0 and not math.isfinite(Bf):
        if Hn is None:
            raise ValueError("the round-off scale without B needs the certificate matrix")
        h_norm = float(np.linalg.norm(Hn))
    cu0, al0 = allowance_base(cost_roundoff, q_scale, cost_n, Bf)
    return _kc.judge_trial(
        cost_n,
        min_eig,
        rho,
        eps,
        roundoff,
        Bf,
        h_norm,
        scale_h,
        cu0,
        al0,
        radius.ROUNDOFF_TOL,
        _GAMMA_16,
        thr.rdg_max,
        thr.eps_max,
        thr.rdg_floor_rel,
    )


def allowance_share(
    cost_up_n: float, allowance_n: float, cost_n: float, thr: TightnessThresholds
) -> float:
    """The part of a trial's rdg due to the round-off allowance alone (:func:`with_roundoff`)."""
    if math.isnan(cost_up_n):
        return 0.0
    return ((cost_up_n - cost_n) + allowance_n) / max(abs(cost_n), thr.rdg_floor_rel)


def with_roundoff(
    lower_n: float,
    gap: float,
    certified: bool,
    cost_n: float,
    cost_up_n: float,
    allowance_n: float,
    thr: TightnessThresholds,
) -> tuple[float, float, bool]:
    """(lower bound, rdg, certified) of a :func:`trial_verdict` result once the round-off
    allowance enters (docs/certificate-radius.md, "Round-off of building Q"): the bound drops by
    ``allowance_n`` and the gap is taken from ``cost_up_n >= f(x_hat)``, i.e. the rdg grows by
    ``(cost_up_n - cost_n + allowance_n) / max(|cost_n|, floor)``."""
    return _kc.roundoff_verdict(
        lower_n, gap, certified, cost_n, cost_up_n, allowance_n, thr.rdg_max, thr.rdg_floor_rel
    )


def weight_span_verdict(est: Any, span: float, thr: TightnessThresholds) -> None:
    """Withdraw the certificate of ``est`` (an ``Estimate``) when its weights span more than
    ``thr.max_weight_span`` (largest / smallest eigenvalue over all weights; NaN or inf
    included): the reason names the span (docs/certificate-radius.md, "Dynamic range")."""
    if not est.certified or span <= thr.max_weight_span:
        return
    from autotight_ros.types import Status

    est.status, est.certified = Status.NOT_CERTIFIED, False
    why = (
        f"weights span {span:.3g} > {thr.max_weight_span:.3g} (largest / smallest): the "
        "smallest terms of the cost vanish in the round-off of the largest when Q is built, "
        "so no certificate (condition the weights or drop the weakest measurements)"
    )
    est.reason = f"{why}; {est.reason}" if est.reason else why


def radius_verdict(
    prob: Any, lifted_radius: float, x: Any, thresholds: TightnessThresholds
) -> tuple[float, float, str]:
    """(radius_pos_m, radius_rot_deg, why-not) of a lifted radius through the problem's
    conditioning (``prob.radius_units``); why-not is empty when both are within the named
    thresholds (``TightnessThresholds.radius_pos_max_m`` / ``radius_rot_max_deg``)."""
    pos, rot = prob.radius_units(lifted_radius, x)
    over = []
    if not pos <= thresholds.radius_pos_max_m:
        over.append(f"position radius {pos:.3g} m > {thresholds.radius_pos_max_m:g} m")
    if not (rot <= thresholds.radius_rot_max_deg or math.isnan(rot)):
        over.append(f"rotation radius {rot:.3g} deg > {thresholds.radius_rot_max_deg:g} deg")
    why = ""
    if over:
        why = (
            "global optimum not unique within the thresholds ("
            + ", ".join(over)
            + "): another pose may fit the data equally well"
        )
    return pos, rot, why


def radius_extra(
    cost_n: float, cost_up_n: float, allowance_n: float, scale_h: float, B: float | None
) -> float:
    """How much the radius proof's gap must grow for the exact data (docs/certificate-radius.md,
    "Round-off of building Q"): ``cost_up_n - cost_n`` plus the allowance without its
    ``delta_H B`` part (the radius kernel has it already)."""
    if math.isnan(cost_up_n):
        return 0.0
    own = 0.0 if B is None or not math.isfinite(B) else radius.ROUNDOFF_TOL * scale_h * B
    return (cost_up_n - cost_n) + max(allowance_n - own, 0.0)


def raised_radius(lifted: float, extra: float, scale_h: float, B: float | None) -> float:
    """The radius of :meth:`Judge.lifted_radius` computed with the gap g, bounded for the gap
    ``g + extra`` (Corollary 1 of docs/certificate-radius.md): its numerator ``g + (max(0,
    -l_1) + delta) B`` is at least ``delta B`` (delta = 256 eps scale_h, scale_h = 1 + sum
    |y_k|), so r, and R,
    grow at most by ``sqrt(1 + extra / (delta B))``."""
    if extra <= 0.0 or not math.isfinite(lifted):
        return lifted
    if B is None or not (math.isfinite(B) and B > 0.0) or not math.isfinite(extra):
        return math.inf
    delta = radius.ROUNDOFF_TOL * scale_h
    return lifted * math.sqrt(1.0 + extra / (delta * B))


def rank_one_svr(second_eig: float, thresholds: TightnessThresholds) -> float:
    """SVR of a certified local solution: H >= 0 (certified) with corank 1 (second eigenvalue
    above ``unique_eig_min``) makes X* = x_hat x_hat^T the unique SDP solution, i.e. rank one
    (docs/core-sdp.md, "SVR of local_certify"): inf; else unknown (NaN)."""
    return float("inf") if second_eig > thresholds.unique_eig_min else float("nan")


class Judge:
    """The rules above for one conditioned constraint set (pose-independent data stacked once:
    the unit-norm matrices as (m*n, n) rows, so ``[M_k x]`` is one product, and as (m, n*n), so
    ``H = Qn + sum_k y_k M_k`` is one product)."""

    def __init__(self, constraints: ConstraintSet, thresholds: TightnessThresholds):
        self.constraints, self.thresholds = constraints, thresholds
        mats = constraints.mats
        m, n = len(mats), constraints.n
        self.mats_flat = np.ascontiguousarray(mats.reshape(m, n * n))
        self.mats_rows = np.ascontiguousarray(mats.reshape(m * n, n))
        self.h_target = float(1.0 / constraints.norms[0])  # <A0/|A0|, x x^T> of a feasible x
        self.h_index = int(np.argmax(np.abs(mats[0].diagonal())))  # A0 = e_h e_h^T
        self.norm0 = constraints.norms[0]  # |A0|: rho = y_0 / |A0|

    def certificate_matrix(self, Qn: np.ndarray, y: np.ndarray) -> np.ndarray:
        """H = sym(Qn + sum_k y_k M_k) (conditioned units)."""
        n = self.constraints.n
        H = Qn + (y @ self.mats_flat).reshape(n, n)
        return 0.5 * (H + H.T)

    def violations(self, x: np.ndarray) -> np.ndarray:
        """x^T M_k x - b_k for every conditioned constraint k."""
        n, m = self.constraints.n, len(self.constraints.mats)
        viol = (self.mats_rows @ x).reshape(m, n) @ x
        viol[0] -= self.h_target
        return viol

    def evaluate(
        self,
        Qn: np.ndarray | None,
        x: np.ndarray,
        cost_n: float,
        y: np.ndarray,
        bound: Callable[[], float | None],
        method: CertificateMethod,
        Hn: np.ndarray | None = None,
        eps_ev: tuple | None = None,
        round_off: float | None = None,
        cost_roundoff: CostRoundoff | None = None,
        q_scale: float = 1.0,
    ) -> Trial:
        """Sound lower bound, residual and verdict of one multiplier vector (conditioned units).
        ``Hn``: its certificate matrix when already formed; ``eps_ev``: (|Hn x|_inf, eigenvalues
        of Hn) when a kernel computed them with Hn; ``round_off``: :meth:`roundoff` of
        (cost_n, y, x) when a kernel computed it; ``cost_roundoff`` / ``q_scale``: how Q was
        built and its scale (:meth:`roundoff_terms`)."""
        if eps_ev is not None:
            eps, ev = float(eps_ev[0]), eps_ev[1]
        elif Hn is None:
            Hn, eps_k, ev = _kc.evaluate(Qn, x, y, self.mats_flat)
            eps = float(eps_k)
        else:
            eps_k, ev = _kc.residual_and_eigenvalues(Hn, x)
            eps = float(eps_k)
        min_eig = float(ev[0])
        rho = float(y[0] / self.norm0)
        if round_off is None:
            round_off = self.roundoff(cost_n, y, x)
        scale_h = h_scale(y)
        lower_n, gap_rdg, inconsistent, certified, cost_up, allowance = judgement(
            cost_n,
            min_eig,
            rho,
            eps,
            round_off,
            bound(),
            Hn,
            scale_h,
            cost_roundoff,
            q_scale,
            self.thresholds,
        )
        return Trial(
            certified,
            eps,
            min_eig,
            float(ev[1]) if len(ev) > 1 else float("nan"),
            y,
            Hn,  # type: ignore[arg-type]  # None only where no caller reads it (eps_ev given)
            lower_n,
            gap_rdg,
            method,
            inconsistent,
            cost_up,
            allowance,
            scale_h,
        )

    def roundoff_terms(
        self,
        cost_roundoff: CostRoundoff | None,
        q_scale: float,
        cost_n: float,
        y: np.ndarray,
        bound: Callable[[], float | None],
        lower_n: float = 0.0,
    ) -> tuple[float, float]:
        """(cost_up_n, allowance_n), conditioned units (docs/certificate-radius.md, "Round-off of
        building Q"): ``f(x_hat) <= cost_up_n`` and ``f* >= lower_n - allowance_n``, with
        allowance = ``delta_H B`` (H and its eigenvalues as computed, delta_H = 256 eps (1 +
        sum |y_k|)) + the forward error of building Q (``cost_roundoff``, None: Q exact) +
        gamma_16 |lower_n| (the scaling back). Without a finite B only the exact-arithmetic bound
        is known (a caller-supplied exact Q, no B: allowance 0)."""
        return allowance_terms(cost_roundoff, q_scale, cost_n, h_scale(y), bound(), lower_n)

    def roundoff(self, cost_n: float, y: np.ndarray, x: np.ndarray) -> float:
        """Largest amount by which a sound lower bound may exceed the cost of the feasible x
        through float round-off and the candidate's own tiny infeasibility (conditioned units):
        x^T H x = cost + rho + sum_k y_k viol_k >= lambda_min |x|^2 (docs/certificate-radius.md)."""
        return float(
            _kr.roundoff(
                self.mats_rows,
                np.ascontiguousarray(x, dtype=float),
                self.h_target,
                np.ascontiguousarray(y, dtype=float),
                float(cost_n),
                radius.ROUNDOFF_TOL,
            )
        )

    def lifted_radius(
        self,
        Hn: np.ndarray,
        x: np.ndarray,
        cost_n: float,
        rho_n: float,
        y: np.ndarray,
        bound: Callable[[], float | None],
    ) -> float:
        """The radius bound (sdp/radius.py, docs/certificate-radius.md) for the conditioned
        certificate matrix Hn (||Qn||_F = 1), in one compiled call (kernels/radius.py)."""
        B, scale_h = bound(), h_scale(y)
        return float(
            _kr.eigh_radius(
                np.ascontiguousarray(Hn, dtype=float),
                np.ascontiguousarray(x, dtype=float),
                float(cost_n),
                float(rho_n),
                self.h_index,
                float("inf") if B is None else float(B),
                scale_h,
                radius.ROUNDOFF_TOL,
            )
        )

    def certificate(
        self,
        tr: Trial,
        q_scale: float,
        cost_n: float,
        x: np.ndarray,
        bound: Callable[[], float | None],
        lifted: float | None = None,
    ) -> Certificate:
        """The published :class:`Certificate` of the chosen trial, in the caller's units, with
        its radius (``lifted``: the radius when a kernel computed it with the same formula)."""
        if lifted is None:
            lifted = self.lifted_radius(tr.Hn, x, cost_n, float(tr.y[0] / self.norm0), tr.y, bound)
        scale_h = tr.scale_h
        if not math.isfinite(scale_h):
            scale_h = h_scale(tr.y)
        return self.publish(
            tr.certified,
            tr.inconsistent,
            tr.eps,
            tr.min_eig,
            tr.second_eig,
            tr.y,
            tr.Hn,
            tr.lower_n,
            tr.rdg,
            tr.method,
            tr.cost_up_n,
            tr.allowance_n,
            scale_h,
            q_scale,
            cost_n,
            bound(),
            lifted,
        )

    def publish(
        self,
        certified: bool,
        inconsistent: bool,
        eps: float,
        min_eig: float,
        second_eig: float,
        y: np.ndarray,
        Hn: np.ndarray,
        lower_n: float,
        gap: float,
        method: CertificateMethod,
        cost_up_n: float,
        allowance_n: float,
        scale_h: float,
        q_scale: float,
        cost_n: float,
        B: float | None,
        lifted: float,
    ) -> Certificate:
        """The :class:`Certificate` of one judged multiplier vector (:func:`judgement`'s
        numbers, conditioned units; ``lifted``: its radius before the round-off of building Q,
        ``scale_h``: :func:`h_scale` of y), in the caller's units: the one assembly for the
        trials of ``sdp.candidates`` (:meth:`certificate`) and for a compiled step that judged
        its own candidate with the same rule (``kernels.wahba_fused``)."""
        thr = self.thresholds
        rho, lam = self.constraints.multipliers(y, q_scale)
        reason = ""
        if not certified:
            reason = (
                f"not certified: rdg {gap:.2e} (max {thr.rdg_max:g}), eps {eps:.2e}, "
                f"lambda_min(H) {min_eig:.2e}"
            )
            share = allowance_share(cost_up_n, allowance_n, cost_n, thr)
            if share > thr.rdg_max:
                reason += (
                    f"; the round-off allowance of building Q and of H alone is {share:.2e} of "
                    "the cost scale (badly scaled weights or data): no certificate is possible"
                )
        if inconsistent:
            reason = (
                f"constraints are wrong: certified lower bound {lower_n * q_scale:.6g} "
                f"is above the feasible cost {cost_n * q_scale:.6g} beyond round-off"
            )
        extra = radius_extra(cost_n, cost_up_n, allowance_n, scale_h, B)
        return Certificate(
            certified,
            eps,
            min_eig,
            rho,
            lam,
            Hn * q_scale,
            lower_n * q_scale,
            gap,
            method,
            cost_n * q_scale,
            reason,
            second_eig=second_eig,
            radius=float(raised_radius(lifted, extra, scale_h, B)),
            inconsistent=inconsistent,
        )

    def conditioned_multipliers(self, multipliers: tuple, q_scale: float) -> np.ndarray:
        """Multipliers (rho, lam) in the caller's units -> y of the conditioned constraints."""
        rho, lam = multipliers
        cons = self.constraints
        lam = np.asarray(lam, dtype=float).reshape(-1)
        if len(lam) != cons.n_input:
            raise ValueError(f"got {len(lam)} multipliers for {cons.n_input} constraints")
        y = np.concatenate([[float(rho)], lam[cons.kept]])
        return y * cons.norms / q_scale

    def radius_of(
        self, Q: Any, x_hat: Any, rho: float, lam: Any, bound: BoundSource
    ) -> tuple[float, bool]:
        """(lifted radius, inconsistent) for multipliers (rho, lam) in the caller's units (e.g.
        from an SDP solve): H = Q + rho A0 + sum lam_i A_i is rebuilt here exactly as the
        certificate does, so the same proof applies (docs/certificate-radius.md, "SDP path")."""
        _, _, lifted, inconsistent = self.sdp_bound(Q, x_hat, rho, lam, bound)
        return lifted, inconsistent

    def sdp_bound(
        self,
        Q: Any,
        x_hat: Any,
        rho: float,
        lam: Any,
        bound: BoundSource,
        cost_roundoff: CostRoundoff | None = None,
    ) -> tuple[float, float, float, bool]:
        """(lower bound in the caller's units, rdg, lifted radius, inconsistent) of multipliers
        (rho, lam) in the caller's units: :meth:`radius_of` plus the sound lower bound with its
        round-off allowance (:meth:`roundoff_terms`, ``cost_roundoff``: how Q was built)."""
        Q = as_dense(Q)
        q_scale = q_scale_of(Q)
        Qn = Q / q_scale
        x = np.asarray(x_hat, dtype=float).reshape(-1)
        if not float(np.max(np.abs(self.violations(x)))) <= self.thresholds.feasibility_tol:
            return -math.inf, math.inf, math.inf, True  # x_hat is a lift: a violated constraint
        y = self.conditioned_multipliers((rho, lam), q_scale)
        Hn = self.certificate_matrix(Qn, y)
        cost_n = float(x @ Qn @ x)
        rho_n = float(y[0] / self.norm0)
        lazy = LazyBound(bound)
        w = lapack.eigvalsh(Hn)
        min_eig = float(w[0])
        rnd = self.roundoff(cost_n, y, x)
        scale_h = h_scale(y)
        # the judge's rule (gap, bound, allowance) with no residual test (eps 0)
        lower_n, gap, inconsistent, _, cost_up, allowance = judgement(
            cost_n,
            min_eig,
            rho_n,
            0.0,
            rnd,
            lazy(),
            Hn,
            scale_h,
            cost_roundoff,
            q_scale,
            self.thresholds,
        )
        lifted = self.lifted_radius(Hn, x, cost_n, rho_n, y, lazy)
        extra = radius_extra(cost_n, cost_up, allowance, scale_h, lazy())
        return lower_n * q_scale, gap, raised_radius(lifted, extra, scale_h, lazy()), inconsistent


__all__ = [
    "Certificate",
    "Judge",
    "allowance_base",
    "allowance_terms",
    "judgement",
    "LazyBound",
    "Trial",
    "h_scale",
    "radius_extra",
    "radius_verdict",
    "raised_radius",
    "rank_one_svr",
    "trial_verdict",
    "weight_span_verdict",
    "with_roundoff",
]
