"""Tightness check of a relaxation with a given constraint set (paper 000 IV-C).

A fixed random instance (:class:`ToySetup`) provides the cost ``Q`` and a candidate global
solution ``x_hat`` from a local solver started at ground truth. The SDP (eq 7/8) is solved with
``A0`` plus the constraints; the relaxation is *cost-tight* when the relative duality gap
``(q_hat - d*) / q_hat`` is below ``TightnessThresholds.rdg_max`` (paper 000 VI-A: 0.1 %) and
*rank-tight* when the SVR of ``X*`` is above ``TightnessThresholds.svr_min`` (paper 000 uses 1e7
with MOSEK; the sdp layer's calibrated Clarabel default is 1e6, see ``sdp/settings.py``).

Learning uses the paper's RDG, relative to ``q_hat`` itself: the estimators' RDG floor
(``rdg_floor_rel``, meant for noise-free poses with ``q_hat ~ 0``) would make the gap relative to
``1e-4 |Q|_F``, which for the small-noise example problems is far larger than ``q_hat`` and would
call relaxations with a 100 % gap cost-tight. The example problems always have noise.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import clarabel
import numpy as np
import scipy.sparse as sp

from autotight_ros.linalg.svec import smat, svec
from autotight_ros.sdp import FastSdpSolver, SdpResult, SdpSettings, TightnessThresholds, rdg, svr
from autotight_ros.sdp.conditioning import as_dense
from autotight_ros.sdp.fast import clarabel_settings, status_name

#: Thresholds of the learning stage: sdp defaults, RDG relative to q_hat (paper 000 IV-C).
# cost-tight at RDG < 0.1 % as in paper 000 VI-A (per-pose certificates use a stricter rdg_max)
LEARNING_THRESHOLDS = TightnessThresholds(rdg_max=1e-3, rdg_floor_rel=1e-12)
#: Clarabel tolerances of the learning stage. The example problems have q_hat / |Q|_F down to
#: ~1e-8 (point-line, noise 1e-3), so the estimators' 1e-9 leaves the dual cost 10 % off q_hat
#: (measured RDG -0.11); at 1e-11 it is within 6e-4 (paper 000 VI-A uses 1e-10 with MOSEK).
# learning keeps Clarabel (the tightness studies and templates were made with it)
LEARNING_SDP_SETTINGS = SdpSettings(
    tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11, solver="clarabel"
)
#: The same with Clarabel's supernodal ``faer`` KKT solver, for the robust problems (65 x 65 and
#: larger, > 1000 constraints): the dense PSD block of the KKT system dominates and faer factors
#: it 6x faster than qdldl (rPPR N = 4: 33 s vs 199 s on the loaded 2-core machine).
LEARNING_SDP_SETTINGS_LARGE = dataclasses.replace(LEARNING_SDP_SETTINGS, direct_solve_method="faer")


@dataclass
class ToySetup:
    """The random instance tightness is judged on: lifter, cost, local solution (IV-C)."""

    lifter: Any
    Q: np.ndarray
    x_hat: np.ndarray  # lifted local solution, x_hat[h] = 1
    cost_local: float  # q_hat = x_hat^T Q x_hat
    theta_gt: Any = None
    measurements: Any = None
    parameters: Mapping[str, np.ndarray] = field(default_factory=dict)
    settings: SdpSettings | None = None  # SDP settings of its checks (None: LEARNING_SDP_SETTINGS)
    #: primary inequality constraints x^T B x <= 0 (the domain of paper 000 VI-D, e.g. |t| <= T)
    inequalities: list = field(default_factory=list)


def make_setup(
    lifter,
    simulate: Callable,
    local_solve: Callable,
    rng: np.random.Generator,
    parameters: Mapping[str, np.ndarray] | None = None,
    settings: SdpSettings | None = None,
    inequalities: Sequence | None = None,
) -> ToySetup:
    """Draw ``(theta_gt, measurements) = simulate(rng)``, run ``local_solve(measurements,
    theta_gt)`` (a local solver started at ground truth, IV-C) and build the :class:`ToySetup`."""
    theta_gt, meas = simulate(rng)
    theta_hat = local_solve(meas, theta_gt)
    Q = np.asarray(lifter.get_Q(meas), dtype=float)
    x_hat = np.asarray(lifter.lift(theta_hat), dtype=float)
    return ToySetup(
        lifter=lifter,
        Q=Q,
        x_hat=x_hat,
        cost_local=float(x_hat @ Q @ x_hat),
        theta_gt=theta_gt,
        measurements=meas,
        parameters=dict(parameters or {}),
        settings=settings,
        inequalities=list(inequalities or []),
    )


@dataclass
class TightnessResult:
    """Outcome of one SDP solve with ``n_constraints`` constraints (A0 not counted)."""

    n_constraints: int
    cost_tight: bool
    rank_tight: bool
    rdg: float
    svr: float
    cost_sdp: float
    dual_cost: float
    status: str
    solve_ms: float
    eigenvalues: list = field(default_factory=list)  # largest eigenvalues of X*, descending
    #: smallest eigenvalue of the certificate H = Q - d A0 + sum lam_i A_i. For the feasible x_hat,
    #: x_hat^T H x_hat = q_hat - d, so a dual cost d above q_hat (RDG < 0) forces h_min_eig < 0:
    #: the dual point is infeasible by that much (a solver accuracy limit, not a valid bound).
    h_min_eig: float = float("nan")

    def is_tight(self, target: str = "rank") -> bool:
        """Cost-tight, and for ``target="rank"`` also rank-tight. A rank-one X* alone is not
        enough: without the substitution constraints the relaxation can have a rank-one optimum
        that is infeasible for the QCQP (then the gap to the local solution shows it)."""
        return self.cost_tight and (target == "cost" or self.rank_tight)

    def to_dict(self) -> dict:
        return {
            k: (float(v) if isinstance(v, (float, np.floating)) else v)
            for k, v in self.__dict__.items()
        }


def check_tightness(
    setup: ToySetup,
    constraints: Sequence,
    thresholds: TightnessThresholds | None = None,
    settings: SdpSettings | None = None,
) -> TightnessResult:
    """Solve the relaxation of ``setup`` with ``A0`` + ``constraints`` and judge its tightness."""
    thresholds = thresholds or LEARNING_THRESHOLDS
    settings = settings or setup.settings or LEARNING_SDP_SETTINGS
    lifter = setup.lifter
    try:
        if setup.inequalities:
            res = solve_with_inequalities(
                setup.Q, lifter.get_A0(), list(constraints), setup.inequalities, settings
            )
        else:
            solver = FastSdpSolver(
                lifter.get_A0(), list(constraints), settings, h_index=lifter.h_index
            )
            res = solver.solve(setup.Q)
    except (ValueError, np.linalg.LinAlgError) as exc:  # e.g. empty or inconsistent constraint set
        return TightnessResult(
            len(constraints),
            False,
            False,
            float("nan"),
            float("nan"),
            float("nan"),
            float("nan"),
            f"error: {exc}",
            float("nan"),
        )
    if not res.ok or res.X is None:
        return TightnessResult(
            len(constraints),
            False,
            False,
            float("nan"),
            float("nan"),
            float("nan"),
            float("nan"),
            res.status,
            res.solve_ms,
        )
    floor = thresholds.rdg_floor_rel * float(np.linalg.norm(setup.Q))
    gap = rdg(setup.cost_local, res.dual_cost, floor)
    ev = np.sort(np.linalg.eigvalsh(res.X))[::-1][:10]
    return TightnessResult(
        n_constraints=len(constraints),
        cost_tight=bool(gap <= thresholds.rdg_max),
        rank_tight=bool(res.svr >= thresholds.svr_min),
        rdg=float(gap),
        svr=float(res.svr),
        cost_sdp=float(res.cost),
        dual_cost=float(res.dual_cost),
        status=res.status,
        solve_ms=float(res.solve_ms),
        eigenvalues=[float(v) for v in ev],
        h_min_eig=float(np.linalg.eigvalsh(as_dense(res.H))[0])
        if res.H is not None
        else float("nan"),
    )


def solve_with_inequalities(
    Q: np.ndarray, A0: Any, As: Sequence, Bs: Sequence, settings: SdpSettings
) -> SdpResult:
    """Dual SDP with primary inequalities (paper 000 eq 1, 8): max rho s.t.
    ``H = Q - rho A0 + sum lam_i A_i + sum mu_j B_j >= 0``, ``mu >= 0``, for constraints
    ``<A_i, X> = 0`` and ``<B_j, X> <= 0``; Clarabel's cone dual is the primal ``X``. Q is scaled
    to unit Frobenius norm and the costs are scaled back."""
    t0 = time.perf_counter()
    Q = np.asarray(Q, dtype=float)
    n = Q.shape[0]
    q_scale = max(float(np.linalg.norm(Q)), 1e-300)
    mats = [A0] + list(As)
    m, k = len(mats), len(Bs)
    cols = [svec(A0)] + [-svec(A) for A in As] + [-svec(B) for B in Bs]
    A_psd = np.stack(cols, axis=1)
    A_nn = np.hstack([np.zeros((k, m)), -np.eye(k)])
    A = sp.csc_matrix(np.vstack([A_psd, A_nn]))
    b = np.concatenate([svec(Q / q_scale), np.zeros(k)])
    q = np.zeros(m + k)
    q[0] = -1.0
    cones = [clarabel.PSDTriangleConeT(n), clarabel.NonnegativeConeT(k)]
    st = clarabel_settings(settings)
    sol = clarabel.DefaultSolver(sp.csc_matrix((m + k, m + k)), q, A, b, cones, st).solve()
    status = status_name(sol.status, settings)
    ms = (time.perf_counter() - t0) * 1e3
    z = np.asarray(sol.z, dtype=float)
    if status not in ("optimal", "inaccurate") or not np.all(np.isfinite(z)):
        return SdpResult.failure(status, ms, iterations=sol.iterations)
    X = smat(z[: len(b) - k], n)
    y = np.asarray(sol.x, dtype=float) * q_scale
    H = Q - y[0] * as_dense(A0)
    for yi, M in zip(y[1:], list(As) + list(Bs)):
        H = H + yi * as_dense(M)
    return SdpResult(
        X=X,
        cost=float(np.sum(Q * X)),
        dual_cost=float(y[0]),
        H=H,
        rho=float(y[0]),
        lam=y[1:],
        status=status,
        svr=svr(X),
        solve_ms=ms,
        iterations=int(sol.iterations),
    )
