"""Fast path: the dual SDP (paper 000 eq 8) assembled once per constraint set, solved by Clarabel.

Clarabel solves ``min q^T y  s.t.  b - A y in K``. With ``y = (rho, lam)`` (``m + 1`` variables),
``q = e_rho`` and ``b - A y = svec(Q + rho A0 + sum lam_i A_i)`` in one PSD triangle cone, only ``b``
depends on the measurements: A, the cone and the settings are built in the constructor and each
``solve(Q)`` only replaces ``b`` (``solver.update(b=...)``). The primal X of eq 7 is Clarabel's cone
dual ``z`` (KKT: ``<A0, X> = 1``, ``<A_i, X> = 0``, ``X >= 0``). This has m + 1 variables instead of
the n(n+1)/2 of the primal svec.

With ``SdpSettings.solver == "ipm"`` (the default) the same pair is first solved by the dense
interior-point method of ``sdp.ipm`` (~10x faster at these sizes, see
docs/performance.md); when it does not report success the pose is solved by Clarabel as before,
``SdpResult.info["ipm_status"]`` says why and ``FastSdpSolver.ipm_fallbacks`` counts it.
"""

from __future__ import annotations

import time

import clarabel
import numpy as np
import scipy.sparse as sp

from autotight_ros.kernels import sdp_post
from autotight_ros.linalg.svec import smat, svec, svec_layout
from autotight_ros.sdp.conditioning import ConstraintSet, as_dense, q_scale_of
from autotight_ros.sdp.ipm import STATUS_NAMES, IpmSdp
from autotight_ros.sdp.result import SdpResult, extract_solution, svr
from autotight_ros.sdp.settings import SdpSettings

_STATUS = {"Solved": "optimal", "AlmostSolved": "inaccurate"}


def clarabel_settings(settings: SdpSettings, time_limit_s: float | None = None):
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_abs = settings.tol_gap_abs
    st.tol_gap_rel = settings.tol_gap_rel
    st.tol_feas = settings.tol_feas
    st.max_iter = settings.max_iter
    st.presolve_enable = False  # keeps every row so that update(b=...) is allowed
    st.direct_solve_method = settings.direct_solve_method
    limit = time_limit_s if time_limit_s is not None else settings.time_limit_s
    if limit is not None:
        st.time_limit = float(limit)
    return st


def status_name(raw, settings: SdpSettings) -> str:
    name = str(raw).split(".")[-1]
    mapped = _STATUS.get(name, name)
    if mapped == "inaccurate" and not settings.accept_almost_solved:
        return name
    return mapped


class FastSdpSolver:
    """Dual-form SDP solver for a fixed constraint set; per pose only the cost data changes."""

    def __init__(
        self,
        A0,
        As,
        settings: SdpSettings | None = None,
        h_index: int | None = None,
        constraints: ConstraintSet | None = None,
    ):
        """``constraints``: the conditioned set of (A0, As) when the caller built it already
        (``ConstraintSet.build`` runs once per problem; the certifier shares it)."""
        self.settings = settings or SdpSettings()
        self.constraints = constraints if constraints is not None else ConstraintSet.build(A0, As)
        n = self.constraints.n
        self.n = n
        self.h_index = int(np.argmax(np.abs(np.diag(as_dense(A0))))) if h_index is None else h_index
        m = len(self.constraints.mats)
        self._A = sp.csc_matrix(-np.stack([svec(M) for M in self.constraints.mats], axis=1))
        self._P = sp.csc_matrix((m, m))
        self._q = np.zeros(m)
        self._q[0] = 1.0
        self._cones = [clarabel.PSDTriangleConeT(n)]
        self._solver = None
        self._solver_limit = "unset"
        svec_layout(n)
        self._ipm = (
            IpmSdp(self.constraints, self.settings) if self.settings.solver == "ipm" else None
        )
        self.ipm_fallbacks = 0  # poses the IPM did not solve (Clarabel solved them instead)
        self._fused = self._fused_arguments() if self._ipm is not None else None

    def _fused_arguments(self) -> tuple:
        """The pose-independent arguments of ``kernels.sdp_post.solve_and_assemble``."""
        ipm, st = self._ipm, self.settings
        assert ipm is not None
        full = ipm.full
        block = ipm.block if ipm.block is not None else full
        k = len(self.constraints.mats)
        return (
            ipm.block is not None,
            ipm.s,
            ipm.f,
            block.ptr,
            block.ri,
            block.ci,
            block.vv,
            block.Lg,
            full.ptr,
            full.ri,
            full.ci,
            full.vv,
            full.Lg,
            ipm.b,
            np.ascontiguousarray(self.constraints.mats.reshape(k, -1), dtype=float),
            np.ascontiguousarray(self.constraints.norms, dtype=float),
            int(self.h_index),
            1.0,  # kernels.sdp_ipm.START_X
            0.5,  # kernels.sdp_ipm.START_S
            float(st.tol_gap_abs),
            float(st.tol_gap_rel),
            float(st.tol_feas),
            int(st.max_iter),
        )

    @property
    def n_constraints(self) -> int:
        """Constraints the solver uses (A0 excluded) after dropping dependent ones."""
        return len(self.constraints.mats) - 1

    def _get_solver(self, b: np.ndarray, time_limit_s):
        if self._solver is not None and self._solver_limit == time_limit_s:
            self._solver.update(b=b)
            return self._solver
        solver = clarabel.DefaultSolver(
            self._P,
            self._q,
            self._A,
            b,
            self._cones,
            clarabel_settings(self.settings, time_limit_s),
        )
        if solver.is_data_update_allowed():
            self._solver, self._solver_limit = solver, time_limit_s
        return solver

    def solve(self, Q, time_limit_s: float | None = None) -> SdpResult:
        """Solve eq 7/8 for cost Q; never raises for solver trouble (status says what happened)."""
        t0 = time.perf_counter()
        fused = self._fused
        if fused is not None and isinstance(Q, np.ndarray) and Q.dtype == np.float64:
            if Q.shape != (self.n, self.n):
                raise ValueError(
                    f"Q has shape {Q.shape}, the constraint set needs {(self.n, self.n)}"
                )
            return self._solve_fused(np.ascontiguousarray(Q), fused, time_limit_s, t0)
        Q = as_dense(Q)
        if Q.shape != (self.n, self.n):
            raise ValueError(f"Q has shape {Q.shape}, the constraint set needs {(self.n, self.n)}")
        q_scale = q_scale_of(Q)
        Qn = Q / q_scale
        ipm_status = None
        if self._ipm is not None:
            try:
                X, y, ipm_status, iterations = self._ipm.solve(Qn)
            except (ArithmeticError, ValueError, np.linalg.LinAlgError, SystemError) as exc:
                ipm_status = f"ipm_exception: {type(exc).__name__}: {exc}"
            if IpmSdp.succeeded(ipm_status):
                res = self._assemble(Q, Qn, q_scale, X, -y, "optimal", iterations)
                res.info["solver"] = "ipm"
                res.solve_ms = (time.perf_counter() - t0) * 1e3
                return res
            self.ipm_fallbacks += 1
        res = self._solve_clarabel(Q, Qn, q_scale, time_limit_s, t0)
        if ipm_status is not None:
            res.info["ipm_status"] = ipm_status
        return res

    def _solve_fused(self, Q: np.ndarray, fused: tuple, time_limit_s, t0: float) -> SdpResult:
        """The IPM route in one compiled call (``kernels.sdp_post``): conditioning, solve and
        result assembly; Clarabel when the IPM does not report success."""
        try:
            out = sdp_post.solve_and_assemble(Q, *fused)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError, SystemError) as exc:
            Qs = as_dense(Q)
            q_scale = q_scale_of(Qs)
            ipm_status = f"ipm_exception: {type(exc).__name__}: {exc}"
        else:
            code, iterations, q_scale, Qs, X, H, cost, rho, lam_kept, ratio, x, x_ok = out
            if code == sdp_post.Q_NOT_FINITE:
                raise ValueError("Q has non-finite entries")
            if code == 0:
                lam = lam_kept
                if not self.constraints.keeps_all:  # dropped constraints get multiplier 0
                    lam = np.zeros(self.constraints.n_input)
                    lam[self.constraints.kept] = lam_kept
                res = SdpResult(
                    X=X,
                    cost=float(cost),
                    dual_cost=-float(rho),
                    H=H,
                    rho=float(rho),
                    lam=lam,
                    status="optimal",
                    svr=float(ratio),
                    iterations=int(iterations),
                )
                res.x = x if x_ok else None
                res.info = {"q_scale": float(q_scale), "solver": "ipm"}
                res.solve_ms = (time.perf_counter() - t0) * 1e3
                return res
            ipm_status = STATUS_NAMES[int(code)]
        self.ipm_fallbacks += 1
        res = self._solve_clarabel(Qs, Qs / q_scale, q_scale, time_limit_s, t0)
        res.info["ipm_status"] = ipm_status
        return res

    def _solve_clarabel(self, Q, Qn, q_scale, time_limit_s, t0) -> SdpResult:
        try:
            solver = self._get_solver(svec(Qn), time_limit_s)
            sol = solver.solve()
        except BaseException as exc:  # Clarabel raises Rust panics as BaseException subclasses
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise
            self._solver = None
            return SdpResult.failure(f"exception: {exc}", (time.perf_counter() - t0) * 1e3)
        status = status_name(sol.status, self.settings)
        return self._result(Q, Qn, q_scale, sol, status, t0)

    def _result(self, Q, Qn, q_scale, sol, status, t0) -> SdpResult:
        y = np.asarray(sol.x, dtype=float)
        z = np.asarray(sol.z, dtype=float)
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(z))) or len(z) == 0:
            return SdpResult.failure(
                status if status not in ("optimal", "inaccurate") else "nan",
                (time.perf_counter() - t0) * 1e3,
                iterations=sol.iterations,
            )
        res = self._assemble(Q, Qn, q_scale, smat(z, self.n), y, status, int(sol.iterations))
        res.solve_ms = (time.perf_counter() - t0) * 1e3
        res.info.update(clarabel_status=str(sol.status), solver="clarabel")
        return res

    def _assemble(self, Q, Qn, q_scale, X, y, status, iterations) -> SdpResult:
        """SdpResult of the conditioned primal X and multipliers y = (rho, lam) (eq 7/8)."""
        Hn = self.constraints.certificate_matrix(Qn, y)
        rho, lam = self.constraints.multipliers(y, q_scale)
        res = SdpResult(
            X=X,
            cost=float(np.sum(Q * X)),
            dual_cost=-rho,
            H=Hn * q_scale,
            rho=rho,
            lam=lam,
            status=status,
            svr=svr(X),
            iterations=iterations,
        )
        try:
            res.x = extract_solution(X, self.h_index)
        except ValueError:
            res.x = None
        res.info = {"q_scale": q_scale}
        return res
