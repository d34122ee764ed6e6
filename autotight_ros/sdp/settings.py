"""Named solver tolerances and tightness thresholds (paper 000 VI-A, paper 001 VI/VII-A).

Paper 000 runs MOSEK with primal/dual feasibility and relative-gap tolerances of 1e-10 and calls a
relaxation rank-tight when SVR > 1e7 and cost-tight when RDG < 0.1 %. Paper 001 uses an eigenvalue
ratio >= 1e6. We use Clarabel (interior point, double precision) on a *conditioned* problem (Q scaled
to unit Frobenius norm, constraint matrices to unit norm, see conditioning.py). Measured with the
estimators' conditioning: at 1e-9 tight Wahba instances (stereo, 3 m, eq 25) reach SVR 5e8..6e9 and
their cost is within 1e-7 (relative) of the Gauss-Newton optimum; at 1e-10..1e-12 Clarabel often
stops with ``AlmostSolved`` (reduced tolerances met) and gains little. Non-tight instances
(primary constraints, aligned anisotropic noise) stay at SVR 1e1..1e3; range-only z is at ~1e9, the
non-rank-tight y lifting at ~2.5. Hence: solver tolerances 1e-9, SVR >= 1e6 (paper 001's ER
threshold; three orders of margin on both sides), RDG <= 1e-5 per pose (paper 000: 1e-3 for tightness studies; see rdg_max). The RDG is computed
against a *certified* lower bound (result.certified_lower_bound), not the raw dual cost, so solver
inaccuracy can only make certification fail, never succeed wrongly. Details: docs/core-sdp.md.
"""

from __future__ import annotations

from dataclasses import dataclass

SOLVERS = ("ipm", "clarabel")


@dataclass(frozen=True)
class SdpSettings:
    """Clarabel interior-point settings used by both SDP paths (reference and fast)."""

    tol_gap_abs: float = 1e-9  # absolute duality gap (conditioned problem, ||Q||_F = 1)
    tol_gap_rel: float = 1e-9  # relative duality gap (paper 000 uses 1e-10 with MOSEK)
    tol_feas: float = 1e-9  # primal / dual feasibility (paper 000: 1e-10)
    max_iter: int = 100  # paper 001 VII-A: MOSEK never needed more than 30
    accept_almost_solved: bool = True  # Clarabel's reduced-accuracy status is still usable
    direct_solve_method: str = "qdldl"  # Clarabel KKT solver ("qdldl" or "faer")
    time_limit_s: float | None = None  # hard budget per solve (None: no limit)
    solver: str = "ipm"  # FastSdpSolver: "ipm" (sdp.ipm, Clarabel when it fails) or "clarabel"

    def __post_init__(self) -> None:
        for name in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
            if not 0 < getattr(self, name) < 1:
                raise ValueError(f"SdpSettings.{name} must lie in (0, 1)")
        if self.max_iter < 1:
            raise ValueError("SdpSettings.max_iter must be >= 1")
        if self.solver not in SOLVERS:
            raise ValueError(f"SdpSettings.solver must be one of {SOLVERS}, not {self.solver!r}")
        if self.time_limit_s is not None and not self.time_limit_s > 0:
            raise ValueError("SdpSettings.time_limit_s must be > 0 or None")


@dataclass(frozen=True)
class TightnessThresholds:
    """When an SDP solution or a certificate counts as tight / certified."""

    svr_min: float = 1e6  # rank one: lambda_1 / lambda_2 of X (paper 001: ER >= 1e6)
    rdg_max: float = 1e-5  # cost gap (q_hat - lower bound) / max(|q_hat|, floor). Paper 000
    #                             judges cost-tightness at 0.1 %; a per-pose certificate must also
    #                             separate distinct minima, and STAR-loc loop-3d_s1 (t = 45.01 s)
    #                             has two 3.4 m apart whose costs differ by 3.2e-4 only. Certified
    #                             global optima reach 1e-10 (local_certify) / <1e-5 (sdp + repair).
    rdg_floor_rel: float = 1e-2  # floor of the RDG denominator, relative to ||Q||_F, so that
    #                             noise-free / low-cost problems (q_hat ~ 0) are judged on an
    #                             absolute gap of rdg_max * rdg_floor_rel = 1e-7 ||Q||_F: the
    #                             certificate's own round-off (|H x| ~ 1e-9) must fit under it
    eps_max: float = 1e-3  # paper 000 VII-C: |H(rho, lam) x_hat|_inf <= eps (conditioned Q)
    feasibility_tol: float = (
        1e-6  # |x^T A_i x| of a candidate (it must be feasible to be certified)
    )
    radius_pos_max_m: float = 0.10  # certify only if every global optimum provably lies within
    #                                 this distance of the estimate (docs/certificate-radius.md)
    radius_rot_max_deg: float = 2.0  # ... and within this rotation angle (Wahba only)
    ambiguity_chi2: float = 9.0  # range-only: a mirror twin farther than radius_pos_max_m that fits
    #                             within this chi-square of the optimum (3 sigma) makes the fix
    #                             ambiguous: not certified (estimators/ambiguity.py)
    max_rotation_std_deg: float = 30.0  # Wahba: a certified pose needs its 1-sigma rotation std
    #                             (covariance, paper 001 Lemma 1) below this; measured: general
    #                             stereo poses <= 14 deg, 1 mm-collinear landmarks >= 100 deg
    max_weight_span: float = 1e15  # never certify when the largest weight exceeds the smallest
    #                               by more than this (~1 / (4 eps)): the smallest terms of the
    #                               cost then vanish in the round-off of the largest when Q is
    #                               built (docs/certificate-radius.md, "Dynamic range")
    unique_eig_min: float = 1e-6  # local_certify reports SVR = inf when a certified H (||Q||_F = 1)
    #                               has its second-smallest eigenvalue above this: corank 1, so the
    #                               SDP solution x_hat x_hat^T is unique (rank one); else SVR NaN

    def __post_init__(self) -> None:
        if not self.svr_min > 1:
            raise ValueError("TightnessThresholds.svr_min must be > 1")
        if not self.max_weight_span > 1:
            raise ValueError("TightnessThresholds.max_weight_span must be > 1")
        for name in (
            "rdg_max",
            "rdg_floor_rel",
            "eps_max",
            "feasibility_tol",
            "unique_eig_min",
            "radius_pos_max_m",
            "radius_rot_max_deg",
            "ambiguity_chi2",
            "max_rotation_std_deg",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"TightnessThresholds.{name} must be > 0")
