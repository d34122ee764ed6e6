"""Plain data types shared by every layer (no ROS imports, no math beyond bookkeeping).

Pose convention (paper 001, eq 5 and eq 18): ``C`` rotates world (map) coordinates into the camera
frame and ``t`` is the translation such that a world point ``m`` seen from the camera is
``C @ m - t``. Hence the camera position in the world is ``C.T @ t`` and its orientation in the
world is ``C.T``. Messages (REP-103) carry the world-frame position and ``C.T`` as quaternion.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from autotight_ros.errors import AutotightError


class InvalidMeasurement(AutotightError, ValueError):
    """Raised by the math layers when the input cannot define a problem (reason in the message)."""


class Strategy(StrEnum):
    """How a pose is estimated (``EstimatorConfig.strategy``, node parameter ``strategy``)."""

    LOCAL_CERTIFY = "local_certify"  # local solve + certificate, SDP fallback
    SDP = "sdp"  # solve the relaxation, extract, certify by SVR/RDG


class Status(StrEnum):
    """``Estimate.status`` (diagnostic key ``status``)."""

    CERTIFIED = "certified"
    NOT_CERTIFIED = "not_certified"
    INVALID_INPUT = "invalid_input"
    SOLVER_ERROR = "solver_error"


class CertificateMethod(StrEnum):
    """Where the certificate's multipliers came from (``sdp.certificate.Certificate.method``)."""

    NONE = "none"  # candidate infeasible, nothing tried
    PROJECTED = "projected"  # given multipliers (e.g. the SDP's), projected
    LEAST_SQUARES = "least_squares"  # min-norm solution of H x = 0
    FAMILY_NEWTON = "family_newton"  # barrier-Newton search over the affine family
    EPS_SDP = "eps_sdp"  # eps-relaxed feasibility SDP (paper 000 VII-C)


class Method(StrEnum):
    """``Estimate.method`` (diagnostic key ``method``, ``method`` column of poses.csv): the strategy,
    and for ``local_certify`` what certified the pose."""

    LOCAL_CERTIFY = "local_certify"  # not certified, no SDP fallback run
    LOCAL_PROJECTED = "local_certify/projected"
    LOCAL_LEAST_SQUARES = "local_certify/least_squares"
    LOCAL_FAMILY_NEWTON = "local_certify/family_newton"
    LOCAL_EPS_SDP = "local_certify/eps_sdp"
    LOCAL_NONE = "local_certify/none"
    SDP_FALLBACK = "local_certify/sdp_fallback"
    SDP = "sdp"

    @classmethod
    def local(cls, certificate_method: str) -> Method:
        """The ``local_certify`` method of a certificate method."""
        return _LOCAL_METHODS.get(certificate_method) or cls(
            f"{cls.LOCAL_CERTIFY}/{certificate_method}"
        )


#: ``Method.local`` by certificate method (the enum lookup without formatting a string)
_LOCAL_METHODS: dict[str, Method] = {
    m.value.split("/", 1)[1]: m for m in Method if m.value.startswith("local_certify/")
}


@dataclass(frozen=True)
class StereoCamera:
    """Rectified stereo pinhole camera (paper 001 appendix E, eq 38); pixels, metres."""

    fu: float
    fv: float
    cu: float
    cv: float
    baseline: float
    sigma_u: float = 1.0
    sigma_v: float = 1.0
    pixel_correlation: float = 0.0  # correlation of the left/right pixel noise

    def __post_init__(self) -> None:
        vals = (
            self.fu,
            self.fv,
            self.cu,
            self.cv,
            self.baseline,
            self.sigma_u,
            self.sigma_v,
            self.pixel_correlation,
        )
        if not all(np.isfinite(v) for v in vals):
            raise InvalidMeasurement(f"stereo camera parameters must be finite, got {vals}")
        if self.fu <= 0 or self.fv <= 0 or self.baseline <= 0:
            raise InvalidMeasurement("stereo camera needs fu > 0, fv > 0 and baseline > 0")
        if self.sigma_u <= 0 or self.sigma_v <= 0:
            raise InvalidMeasurement("pixel noise sigma_u and sigma_v must be > 0")
        if not -1.0 < self.pixel_correlation < 1.0:
            raise InvalidMeasurement("pixel_correlation must lie in (-1, 1)")


@dataclass
class PointMap:
    """Known map: landmark (or anchor) ids and their world positions, shape (M, 3)."""

    ids: np.ndarray
    points: np.ndarray

    def __post_init__(self) -> None:
        self.ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        self.points = np.asarray(self.points, dtype=float).reshape(-1, 3)
        if len(self.ids) != len(self.points):
            raise InvalidMeasurement("map ids and points differ in length")
        if len(np.unique(self.ids)) != len(self.ids):
            raise InvalidMeasurement("map has duplicate ids")
        if not np.all(np.isfinite(self.points)):
            raise InvalidMeasurement("map has non-finite coordinates")
        self._order = np.argsort(self.ids, kind="stable")  # ids sorted: lookup by bisection
        self._sorted_ids = self.ids[self._order]

    def lookup(self, ids: Any) -> tuple[np.ndarray, np.ndarray]:
        """Return (points (N,3) with NaN rows for unknown ids, known mask (N,)); one
        ``searchsorted`` over the sorted map ids (no per-id Python loop)."""
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        pts = np.full((len(ids), 3), np.nan)
        if len(self._sorted_ids) == 0:
            return pts, np.zeros(len(ids), dtype=bool)
        pos = np.minimum(np.searchsorted(self._sorted_ids, ids), len(self._sorted_ids) - 1)
        known = self._sorted_ids[pos] == ids
        pts[known] = self.points[self._order[pos[known]]]
        return pts, known

    def __len__(self) -> int:
        return len(self.ids)


@dataclass
class Pose:
    """SE(3) pose in the paper-001 convention: camera point = C @ world point - t."""

    C: np.ndarray
    t: np.ndarray

    @property
    def position(self) -> np.ndarray:
        """Camera origin in world coordinates."""
        return self.C.T.dot(self.t)  # ndarray.dot: the same BLAS call without matmul's overhead

    @property
    def R_world_cam(self) -> np.ndarray:
        """Orientation of the camera frame in the world (maps camera vectors to world)."""
        return self.C.T

    @staticmethod
    def from_world(R_world_cam: np.ndarray, position: np.ndarray) -> Pose:
        C = np.asarray(R_world_cam, dtype=float).T
        return Pose(C=C, t=C @ np.asarray(position, dtype=float))


@dataclass
class WahbaMeasurements:
    """Matrix-weighted Wahba data (paper 001 Problem 18): landmark k in world (N,3), its
    Euclidean pseudo-measurement in the camera frame (N,3), and weights W_k = Sigma_k^-1 (N,3,3)."""

    landmarks: np.ndarray
    points: np.ndarray
    weights: np.ndarray
    ids: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.landmarks)


@dataclass
class RangeMeasurements:
    """Range-only data for one position (paper 000 eq 26): anchors (N,3), ranges (N,) [m]."""

    anchors: np.ndarray
    ranges: np.ndarray
    sigmas: np.ndarray | None = None
    ids: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.ranges)


@dataclass
class Estimate:
    """One estimated pose (stereo) or position (range-only) with its certificate.

    status: a :class:`Status`; method: a :class:`Method` (both plain strings on the wire).
    covariance: stereo 6x6 over [position (world, m), rotation (world, rad)] in REP-103 order;
    range-only 3x3 over position. None when it could not be formed.
    timings: milliseconds per stage, e.g. {"local": .., "certify": .., "sdp": .., "total": ..}.
    """

    status: str
    certified: bool = False
    method: str = ""
    pose: Pose | None = None
    position: np.ndarray | None = None
    svr: float = float("nan")
    rdg: float = float("nan")
    cost: float = float("nan")
    dual_cost: float = float("nan")
    covariance: np.ndarray | None = None
    n_measurements: int = 0
    reason: str = ""
    timings: dict = field(default_factory=dict)
    stamp: float | None = None
    n_rejected: int = 0
    # chi-square consistency of the optimum with the noise model (estimators/consistency.py)
    chi2: float = float("nan")
    chi2_bound: float = float("nan")
    chi2_dof: int = 0
    consistent: bool | None = None
    outlier_ids: list = field(default_factory=list)  # landmarks the robust front end rejected
    robust: str = ""  # range: "tls-certified" | "consensus" | "none" (estimators/range_robust.py)
    radius_pos_m: float = float("inf")  # every global optimum lies within this distance [m]
    radius_rot_deg: float = float("inf")  # and this rotation angle [deg] (NaN: no rotation)
    # every pose whose cost is within delta-chi2 of the estimate's lies within these
    # (sdp/confidence.py, docs/certificate-radius.md "Confidence radius"); inf: not proved
    conf_radius_pos_m: float = float("inf")
    conf_radius_rot_deg: float = float("inf")
    confident: bool | None = None  # confidence radius within its limits (estimators/trust.py)
    gap_rel_cost: float = float("nan")  # (cost - dual_cost) / |cost| (rdg is relative to
    #                                       max(|cost|, 1e-2 ||Q||_F), docs/trust.md)
    n_rectification_rejected: int = 0  # stereo rows refused by the rectification test
    # stereo: pixel cost (eq 38) at the estimate minus that at the pixel-space optimum; above
    # chi2.ppf(level, 6) the pose is not confident (estimators/trust.py); NaN: not computed
    pixel_lr: float = float("nan")
    # stereo: pixel cost of a second, distinct minimum (planar twin) minus the best; at or below
    # chi2.ppf(level, 6) the pose is not confident; inf: none found, NaN: not computed
    pixel_twin_lr: float = float("nan")

    @property
    def ok(self) -> bool:
        return self.status in (Status.CERTIFIED, Status.NOT_CERTIFIED)

    @property
    def trusted(self) -> bool:
        """Certified, consistent with the noise model (the test ran and passed) and confident
        (confidence radius within its limits); the one trust rule (estimators/trust.py)."""
        return bool(self.certified and self.consistent is True and self.confident is not False)
