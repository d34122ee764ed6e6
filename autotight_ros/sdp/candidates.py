"""Candidate multipliers of a certificate, behind one small interface (paper 000 eq 9, VII-C).

A certificate of x_hat is any (rho, lam) with ``H(rho, lam) x_hat = 0`` and ``H >= 0``; soundness
does not rest on how they are found (``sdp.judge`` bounds the optimum from whatever it gets).
Each source proposes multiplier vectors and has each one judged (``Context.evaluate`` ->
``sdp.judge.Judge.evaluate``), stopping at the first certified one:

- :class:`RepairedMultipliers`: multipliers from elsewhere (an SDP solve with the same
  constraint set) corrected by the smallest change that makes ``H x_hat = 0`` hold in the
  least-squares sense (``projected``);
- :class:`FrameMultipliers`: local multipliers computed in a problem-specific canonical frame
  (Wahba: ``problems/wahba_frame.py`` ``RotationFrame``; no per-pose QR/SVD, a 9x9 instead of
  a 12x12 eigen-decomposition), arithmetic in ``kernels.certificate``;
- :class:`LocalMultipliers`: the min-norm least-squares solution of ``[A0 x, A_1 x, ...] y =
  -Q x`` and, with redundant constraints, a few barrier-Newton steps over the affine family of
  solutions (``multiplier_search.FamilySearch``);
- :class:`EpsSdpMultipliers`: the epsilon-relaxed feasibility SDP ``min eps s.t. |H x_hat| <= eps
  1, H >= 0`` over the whole family (only useful with redundant constraints).

``search(ctx)`` returns the first certified trial or the best one (None: nothing to propose);
``keeps_uncertified`` says whether an uncertified result of the source may replace the best so
far (the frame's candidates are extra: only a certified one counts).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import clarabel
import numpy as np
import scipy.sparse as sp
from scipy.linalg import lapack as scipy_lapack

from autotight_ros.kernels import certificate as _kc
from autotight_ros.linalg import lapack
from autotight_ros.linalg.svec import svec
from autotight_ros.problems.base import CostRoundoff
from autotight_ros.sdp.conditioning import ConstraintSet
from autotight_ros.sdp.fast import clarabel_settings, status_name
from autotight_ros.sdp.judge import Judge, Trial
from autotight_ros.sdp.multiplier_search import NULL_RTOL, Z_RADIUS, FamilySearch
from autotight_ros.sdp.result import rdg
from autotight_ros.sdp.settings import SdpSettings
from autotight_ros.types import CertificateMethod

#: the QR fast path of the min-norm multipliers needs its kept triangle this well conditioned
#: (it solves the normal equations of that triangle); else the SVD path runs
QR_MIN_RATIO = 1e-6
#: barrier-Newton candidates tried in the rotation frame before the general path runs
FRAME_NEWTON_STEPS = 3


class Context:
    """One candidate x_hat on the conditioned problem (``||Qn||_F = 1``): what every source
    needs, and the judge; remembers the first trial whose bound exceeds the feasible cost."""

    __slots__ = (
        "judge",
        "Qn",
        "x",
        "cost_n",
        "MX",
        "Qnx",
        "bound",
        "inconsistent",
        "cost_roundoff",
        "q_scale",
    )

    def __init__(
        self,
        judge: Judge,
        Qn: np.ndarray,
        x: np.ndarray,
        cost_n: float,
        MX: np.ndarray,
        Qnx: np.ndarray,
        bound: Callable[[], float | None],
        cost_roundoff: CostRoundoff | None = None,
        q_scale: float = 1.0,
    ):
        """``cost_roundoff``: how Q was built (its forward error; None: Q is exact), with
        ``q_scale`` = |Q|_F (``Judge.roundoff_terms``)."""
        self.judge, self.Qn, self.x, self.cost_n = judge, Qn, x, cost_n
        self.MX, self.Qnx, self.bound = MX, Qnx, bound
        self.cost_roundoff, self.q_scale = cost_roundoff, q_scale
        self.inconsistent: Trial | None = None

    def evaluate(
        self,
        y: np.ndarray,
        method: CertificateMethod,
        Hn: np.ndarray | None = None,
        eps_ev: tuple | None = None,
        round_off: float | None = None,
    ) -> Trial:
        """The judge's verdict on multipliers y (``Judge.evaluate``)."""
        trial = self.judge.evaluate(
            self.Qn,
            self.x,
            self.cost_n,
            y,
            self.bound,
            method,
            Hn,
            eps_ev,
            round_off,
            cost_roundoff=self.cost_roundoff,
            q_scale=self.q_scale,
        )
        if trial.inconsistent and self.inconsistent is None:
            self.inconsistent = trial
        return trial


class CandidateSource(Protocol):
    """A source of candidate multipliers (module docstring)."""

    keeps_uncertified: bool

    def search(self, ctx: Context) -> Trial | None:
        """First certified trial, else the best (or last) one; None when nothing applies."""


class RepairedMultipliers:
    """``projected``: given multipliers y0 (conditioned) plus the least-squares correction dy
    of ``[M_k x]^T (y0 + dy) = -Qn x``."""

    keeps_uncertified = True

    def __init__(self, y0: np.ndarray):
        self.y0 = y0

    def search(self, ctx: Context) -> Trial | None:
        dy = np.linalg.lstsq(ctx.MX.T, -ctx.Qnx - ctx.MX.T @ self.y0, rcond=None)[0]
        return ctx.evaluate(self.y0 + dy, CertificateMethod.PROJECTED)


class FrameMultipliers:
    """Local multipliers in the certificate frame (``RotationFrame.kernel_arrays``): the
    canonical min-norm multipliers when S(0) is already positive definite, then up to
    FRAME_NEWTON_STEPS barrier-Newton steps, each mapped back to x (``kernels.certificate``)."""

    keeps_uncertified = False

    def __init__(self, frame: Any):
        self.frame = frame

    def search(self, ctx: Context) -> Trial | None:
        x, Qn = ctx.x, ctx.Qn
        if abs(float(x[-1]) - 1.0) > 1e-9:
            return None
        Ur, P0, Mc, mats_flat, span_pinv, Sk_rows, N0 = self.frame.kernel_arrays()
        cert_flat = ctx.judge.mats_flat
        ok, S0, y0c, R, e, V, y, H, eps, ev = _kc.frame_first(
            Qn, x, Ur, P0, Mc, mats_flat, span_pinv, cert_flat
        )
        if not ok:
            return None
        trial = None
        if e[0] > 0:
            trial = ctx.evaluate(y, CertificateMethod.LEAST_SQUARES, H, (eps, ev))
            if trial.certified:
                return trial
        k = N0.shape[1]
        if k == 0:
            return trial
        t, kappa, e = _kc.family_start(S0, e)
        z = np.zeros(k)
        for it in range(FRAME_NEWTON_STEPS):
            go, z, t, kappa, y, H, eps, ev = _kc.frame_next(
                S0,
                Sk_rows,
                z,
                t,
                kappa,
                e,
                V,
                it,
                Z_RADIUS,
                N0,
                y0c,
                R,
                Qn,
                x,
                mats_flat,
                span_pinv,
                cert_flat,
            )
            if not go:
                break
            trial = ctx.evaluate(y, CertificateMethod.FAMILY_NEWTON, H, (eps, ev))
            if trial.certified:
                return trial
        return trial


@dataclass
class Evaluated:
    """What a compiled local step already computed at its solution x (conditioned units,
    ``||Qn||_F = 1``): the certificate preamble, the bound ``B >= |x*|^2`` and the numbers of
    one source's candidates, each a row ``(family, lambda_min, second eigenvalue, |H x|_inf,
    rho, round-off)`` with its multipliers ``ys[i]`` and matrix ``hs[i]``. ``frame``: every
    candidate :class:`FrameMultipliers` evaluates (``stopped``: the list ends at the one the
    kernel's verdict certified); ``local``: the min-norm candidate of :class:`LocalMultipliers`
    (full-rank branch, no redundancy). ``lifted``: the radius of the last row, computed with it.
    ``judge``: the judge whose constraint stacks the kernel used (a certifier with another
    constraint set ignores these numbers)."""

    judge: Judge
    q_scale: float
    Qn: np.ndarray
    Qnx: np.ndarray
    cost_n: float
    MX: np.ndarray
    max_viol: float
    bound: float | None
    rows: np.ndarray
    ys: np.ndarray
    hs: np.ndarray
    source: str  # "frame" | "local"
    stopped: bool = False
    lifted: float | None = None


class EvaluatedCandidates:
    """The candidates of an :class:`Evaluated` judged by the one judge in the order the source
    (``fallback``) would evaluate them: first certified, else the last; ``fallback`` computes
    them itself when the list ended at a candidate the judge does not certify (kernel and
    verdict disagree) while more would follow."""

    def __init__(self, ev: Evaluated, fallback: Any, keeps_uncertified: bool):
        self.ev, self.fallback, self.keeps_uncertified = ev, fallback, keeps_uncertified
        self.last: Trial | None = None

    def search(self, ctx: Context) -> Trial | None:
        ev, self.last = self.ev, None
        rows = ev.rows.tolist()
        trial, i = None, -1
        for i, row in enumerate(rows):
            method = (
                CertificateMethod.FAMILY_NEWTON if row[0] > 0.5 else CertificateMethod.LEAST_SQUARES
            )
            trial = ctx.evaluate(ev.ys[i], method, ev.hs[i], (row[3], row[1:3]), row[5])
            if trial.certified:
                break
        if trial is None:
            return None
        if not trial.certified and ev.stopped:
            return self.fallback.search(ctx)
        if i == len(rows) - 1:
            self.last = trial  # its radius came with the numbers (``Evaluated.lifted``)
        return trial


class LocalMultipliers:
    """Min-norm multipliers, then (with redundant constraints) the barrier-Newton family
    search (multiplier_search.py)."""

    keeps_uncertified = True

    def __init__(self, constraints: ConstraintSet):
        m, n = len(constraints.mats), constraints.n
        self.constraints = constraints
        self.has_redundancy = m > n
        self.lstsq_rcond = np.finfo(float).eps * max(m, n)  # numpy lstsq's default cut-off

    def search(self, ctx: Context) -> Trial | None:
        judge, x, cost_n = ctx.judge, ctx.x, ctx.cost_n
        thr = judge.thresholds
        y, null = self.min_norm_multipliers(ctx.MX, -ctx.Qnx)
        if not self.has_redundancy or null.shape[1] == 0:
            return ctx.evaluate(y, CertificateMethod.LEAST_SQUARES)
        H0 = judge.certificate_matrix(ctx.Qn, y)
        search = FamilySearch(H0, x, null, judge.mats_flat)
        ls = None
        lam_s = float(search.compressed_eigh[0][0])  # >= lambda_min(H0) (interlacing)
        rho = float(y[0] / self.constraints.norms[0])
        B = ctx.bound() if lam_s < 0 else None
        if not (
            lam_s < 0
            and B is not None
            and math.isfinite(B)
            and rdg(cost_n, -rho + lam_s * B, floor=thr.rdg_floor_rel) > thr.rdg_max
        ):
            ls = ctx.evaluate(y, CertificateMethod.LEAST_SQUARES, H0)
            if ls.certified:
                return ls
        # else: even the upper estimate of its lower bound fails, so the min-norm multipliers
        # cannot certify; skip their eigen-decomposition and go on with the family
        best = ls
        for dz in search.candidates():
            fam = ctx.evaluate(y + dz, CertificateMethod.FAMILY_NEWTON)
            if fam.certified:
                return fam
            if best is None or fam.rdg < best.rdg:
                best = fam
        if ls is None:
            ls = ctx.evaluate(y, CertificateMethod.LEAST_SQUARES, H0)
            if ls.certified or best is None or ls.rdg <= best.rdg:
                best = ls
        return best

    def min_norm_multipliers(self, MX: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(y, N): the min-norm least-squares solution of ``[M_k x]^T y = b`` (numpy lstsq's
        cut-off eps * max(m, n)) and an orthonormal basis N of the null space of ``[M_k x]^T``
        (cut-off NULL_RTOL), which parametrises the family ``y + N z`` of equally good solutions.

        Fast path: pivoted QR ``MX P = Q R`` (rank-revealing; the range of MX is spanned by the
        first r columns of Q, its orthogonal complement is N) when both cut-offs give the same
        rank and the kept block is well conditioned; otherwise one SVD (exactly numpy's lstsq).
        """
        m = MX.shape[0]
        qr, jpvt, tau, _, info = scipy_lapack.dgeqp3(MX)
        if info == 0:
            d = np.abs(qr.diagonal())
            d0 = float(d[0]) if len(d) else 0.0
            r = int(np.count_nonzero(d > self.lstsq_rcond * d0)) if d0 > 0 else 0
            r_null = int(np.count_nonzero(d > NULL_RTOL * d0)) if d0 > 0 else 0
            if r == r_null and r > 0 and float(d[r - 1]) > QR_MIN_RATIO * d0:
                kk = min(m, qr.shape[1])  # Householder reflectors
                full = np.zeros((m, m))
                full[:, :kk] = qr[:, :kk]
                tau_full = np.zeros(m)
                tau_full[:kk] = tau[:kk]
                Qf, _, info = scipy_lapack.dorgqr(full, tau_full)
                R_r = np.triu(qr[:r])  # [R11 R12] (r x n), columns permuted
                Pb = b[jpvt - 1]  # P^T b
                w, ok = lapack.spd_solve(R_r @ R_r.T, R_r @ Pb)
                if info == 0 and ok:
                    return Qf[:, :r] @ w, Qf[:, r:]
        U, sv, Vt = lapack.svd(MX.T)
        s0 = float(sv[0])
        r = int(np.count_nonzero(sv > self.lstsq_rcond * s0)) if s0 > 0 else 0
        r_null = int(np.count_nonzero(sv > NULL_RTOL * s0)) if s0 > 0 else 0
        return Vt[:r].T @ ((U[:, :r].T @ b) / sv[:r]), Vt[r_null:].T


class EpsSdpMultipliers:
    """``eps_sdp``: min eps s.t. -eps <= H x <= eps, H >= 0 over (rho, lam) (paper 000 VII-C),
    solved with Clarabel."""

    keeps_uncertified = True

    def __init__(self, constraints: ConstraintSet, settings: SdpSettings):
        self.constraints, self.settings = constraints, settings
        self._svec_mats: np.ndarray | None = None

    def search(self, ctx: Context) -> Trial | None:
        y = self.solve(ctx.Qn, ctx.x, ctx.MX)
        return None if y is None else ctx.evaluate(y, CertificateMethod.EPS_SDP)

    def solve(self, Qn: np.ndarray, x: np.ndarray, MX: np.ndarray) -> np.ndarray | None:
        cons = self.constraints
        n, m = cons.n, len(cons.mats)
        if self._svec_mats is None:
            self._svec_mats = np.stack([svec(M) for M in cons.mats], axis=1)
        ones = np.ones((n, 1))
        A = np.block(
            [
                [-MX.T, -ones],
                [MX.T, -ones],
                [-self._svec_mats, np.zeros((self._svec_mats.shape[0], 1))],
            ]
        )
        Qx = Qn @ x
        b = np.concatenate([Qx, -Qx, svec(Qn)])
        q = np.zeros(m + 1)
        q[-1] = 1.0
        cones = [clarabel.NonnegativeConeT(2 * n), clarabel.PSDTriangleConeT(n)]
        try:
            solver = clarabel.DefaultSolver(
                sp.csc_matrix((m + 1, m + 1)),
                q,
                sp.csc_matrix(A),
                b,
                cones,
                clarabel_settings(self.settings),
            )
            sol = solver.solve()
        except BaseException as exc:
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise
            return None
        if status_name(sol.status, self.settings) not in ("optimal", "inaccurate"):
            return None
        y = np.asarray(sol.x, dtype=float)[:m]
        return y if np.all(np.isfinite(y)) else None
