"""Estimator configuration (all numbers that matter are named here or in sdp/settings.py)."""

from __future__ import annotations

from dataclasses import dataclass, field

from autotight_ros.sdp.settings import SdpSettings, TightnessThresholds
from autotight_ros.types import Strategy

STRATEGIES = tuple(Strategy)
CONSTRAINT_SETS = ("templates", "analytic", "primary")

#: the thresholds travel with the configuration: nodes and bag tools import them from here
__all__ = ["CONSTRAINT_SETS", "STRATEGIES", "EstimatorConfig", "SdpSettings", "TightnessThresholds"]


@dataclass(frozen=True)
class EstimatorConfig:
    """How a pose is estimated and certified.

    strategy: ``local_certify`` (closed form -> Gauss-Newton -> certificate, SDP fallback) or
    ``sdp`` (solve the relaxation, extract the rank-one solution, certify by SVR and RDG).
    constraints: redundant set: ``templates`` (default: the learned templates shipped in
    ``config/templates``, paper 000 V; read by ``autotight_ros.constraints.template_provider``),
    ``analytic`` (paper 001 eq 25 for Wahba; kept as a test oracle) or ``primary`` (none).
    min_measurements: None means the estimator default (4 landmarks / 4 anchors).
    max_solve_ms: optional budget for one estimate; exceeding it gives status ``solver_error``.
    """

    strategy: Strategy = Strategy.LOCAL_CERTIFY
    thresholds: TightnessThresholds = field(default_factory=TightnessThresholds)
    sdp: SdpSettings = field(default_factory=SdpSettings)
    constraints: str = "templates"
    templates_dir: str | None = None
    max_solve_ms: float | None = None
    min_measurements: int | None = None
    refine_sdp_solution: bool = True  # Gauss-Newton polish of the extracted SDP solution
    certificate_sdp: bool = False  # run the eps-SDP of paper 000 VII-C before the full SDP
    sdp_fallback: bool = True  # local_certify: solve the SDP when not certified
    range_lifting: str = "z"  # range-only substitution (paper 000 eq 27 "z" / 28 "y")
    ransac: bool = False  # stereo front end (cv2.solvePnPRansac), off by default
    ransac_reprojection_px: float = 3.0
    ransac_iterations: int = 100
    ransac_confidence: float = 0.999
    ransac_method: str = "points3"  # "points3": 3-point absolute orientation + chi2 gate
    # (estimators/robust_stereo.py); "epnp": cv2.solvePnPRansac
    ransac_gate_level: float = 0.999  # chi2(3) quantile of the Mahalanobis inlier gate
    ransac_max_iterations: int = 2000  # cap of the adaptive iteration count
    consistency_level: float = 0.999  # chi2 quantile of the consistency test (consistency.py)
    # trust (estimators/trust.py): the confidence radius (poses within chi2.ppf(level, 6) of the
    # estimate's cost) must lie within these (default inf: published, not a gate -- the bound
    # is 2-20x looser than the likelihood region, docs/trust.md); the stereo rectification limit
    # in sigmas of v_l - v_r
    conf_radius_max_pos_m: float = float("inf")
    conf_radius_max_rot_deg: float = float("inf")
    # compute the confidence radius (~1 ms per stereo pose) even when neither limit uses it
    # (studies, tools); without a limit and without this it stays inf (nothing proved)
    always_conf_radius: bool = False
    rectification_max_sigma: float = 4.0
    min_trusted_measurements: int = 4  # stereo: fewer landmarks are never trusted (3 landmarks
    #                                       with one wrong-row keypoint: 23 % trusted and wrong,
    #                                       tools/small_frame_trust.py; docs/trust.md)
    # stereo precision gate: trusted only when ``error_bound_sigmas`` published position sigmas
    # (widest axis of the covariance) lie within ``max_position_error_m`` (inf: no gate). On by
    # default (0.5 m, 5 sigma): no trusted tag-wall pose of the families is more than 0.5 m or
    # 5 sigma off; with a limit a planar twin within delta-chi2 is covered by the covariance
    # instead of refused. It needs an honest noise model (calibration/stereo_noise.py
    # fit_half_split_noise; docs/trust.md)
    max_position_error_m: float = 0.5
    error_bound_sigmas: float = 5.0
    # range (RobustRangeLocalizer): test a trusted fix against every other subset explanation of
    # the window (trust.assess_range_subsets; swapped anchors) on EVERY trusted fix. Off by
    # default: on every fix it costs STAR-loc loop-2d-fast_s1 (8 anchors, calibrated) 99.7 ->
    # 88.3 % trusted; RobustRangeConfig.subset_check ("rejected", the default) runs it on the
    # fixes whose consensus rejected ranges (docs/trust.md, docs/range-robust.md section 13)
    range_subset_check: bool = False
    # stereo: declared calibration uncertainty (1 sigma; 0 = exact): focal length fu = fv [px],
    # principal point cu, cv [px], baseline [m]; enters the covariance and the pixel test
    calib_sigma_focal_px: float = 0.0
    calib_sigma_principal_px: float = 0.0
    calib_sigma_baseline_m: float = 0.0

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGIES:
            raise ValueError(
                f"strategy must be one of {tuple(map(str, STRATEGIES))}, got {self.strategy!r}"
            )
        object.__setattr__(self, "strategy", Strategy(self.strategy))
        if self.constraints not in CONSTRAINT_SETS:
            raise ValueError(
                f"constraints must be one of {CONSTRAINT_SETS}, got {self.constraints!r}"
            )
        if self.max_solve_ms is not None and not self.max_solve_ms > 0:
            raise ValueError("max_solve_ms must be > 0 or None")
        if self.min_measurements is not None and self.min_measurements < 1:
            raise ValueError("min_measurements must be >= 1")
        if self.ransac_method not in ("points3", "epnp"):
            raise ValueError("ransac_method must be 'points3' or 'epnp'")
        for name in ("consistency_level", "ransac_gate_level", "ransac_confidence"):
            if not 0.0 < getattr(self, name) < 1.0:
                raise ValueError(f"{name} must lie in (0, 1), got {getattr(self, name)}")
        for name in ("conf_radius_max_pos_m", "conf_radius_max_rot_deg", "rectification_max_sigma"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.min_trusted_measurements < 1:
            raise ValueError("min_trusted_measurements must be >= 1")
        for name in ("max_position_error_m", "error_bound_sigmas"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0 (inf: no limit), got {getattr(self, name)}")
        for name in ("calib_sigma_focal_px", "calib_sigma_principal_px", "calib_sigma_baseline_m"):
            v = getattr(self, name)
            if not (v >= 0 and v < float("inf")):
                raise ValueError(f"{name} must be finite and >= 0, got {v}")
        if self.range_lifting not in ("z", "y"):
            raise ValueError("range_lifting must be 'z' or 'y'")
