"""What to learn for each problem: lifter, variable groups (table II), random example problem
(VII-A: random setups only) and the local solver used for the tightness check (IV-C).

- ``wahba``: point-point registration (paper 000 VI-D, PPR): single-pose Wahba
  (:class:`~autotight_ros.problems.wahba.WahbaLifter`, ``x = [vec(C), t, h]``) with ``W_k = I``,
  N = 3 landmarks, noise 1e-2 (table II).
- ``point-line``: point-line registration (PLR): the same lifter with degenerate weights
  ``W_k = I - v_k v_k^T`` (eq 36b), N = 5, noise 1e-3.
- ``stereo-2d`` (stretch, AutoTight only): 2-D stereo localization with the reprojection error
  (VI-C), lifting ``u`` or ``ut`` (u and u kron t), N = 3 fixed landmarks, 1 px noise
  (:mod:`autotight_ros.learning.stereo2d`); the landmark-specific constraints are reported, not
  shipped.
- ``range-only``: :class:`~autotight_ros.problems.range_only.RangeOnlyLifter` with lifting z (eq 27)
  or y (eq 28), N = 3 positions, N_m = 10 anchors, noise 1e-2, unit cube; groups
  ``{h, x_0}, {h, s_0}, {h, x_0, s_0}`` (s = z or y).
- ``rppr``: robust (TLS) point-point registration (VI-D, eq 42-43) with the lifting
  ``z_i = w_i theta`` (:mod:`autotight_ros.problems.registration_tls`), N = 4, one outlier,
  noise 1e-2 (outliers 1e0), the six groups of table II, target cost-tightness.
- ``rplr``: robust point-line registration (eq 41), the same lifter with the point-line residual,
  N = 6, one outlier, direction noise 1e-3 (outliers 1e-1), the same groups.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from autotight_ros.geometry.so3 import random_rotation
from autotight_ros.learning.autotemplate import VariableGroup
from autotight_ros.local.range_gn import gauss_newton_range
from autotight_ros.local.wahba_gn import gauss_newton_se3
from autotight_ros.problems.range_only import RangeOnlyLifter
from autotight_ros.problems.wahba import WahbaLifter
from autotight_ros.sdp import SdpSettings
from autotight_ros.types import Pose, WahbaMeasurements

PROBLEMS = ("wahba", "range-only", "point-line", "stereo-2d", "range-tls", "rppr", "rplr")
#: Side of the cube that range-only positions and anchors are drawn from when learning. A unit
#: cube keeps Q well scaled (with the lifter's default 10 m box, |Q| ~ 1e5 q_hat and Clarabel's
#: SDP answers are off by more than the 0.1 % RDG threshold). The templates are scale-free, and
#: the estimators condition real data to unit scale as well (``condition_ranges``).
LEARNING_BOX = 1.0


@dataclass
class LearningSpec:
    """Everything the learning CLI needs for one problem."""

    problem: str
    lifting: str | None
    lifter: object
    groups: list[VariableGroup]
    simulate: Callable  # rng -> (theta_gt, measurements)
    local_solve: Callable  # (measurements, init) -> theta
    setup_info: dict = field(default_factory=dict)
    parameter_lifting: str = "none"
    use_primary: bool = True
    target: str = "rank"
    mode: str = "autotemplate"  # "autotight": learn on the whole example only (no templates)
    sdp_settings: SdpSettings | None = None  # tightness-check SDP (None: LEARNING_SDP_SETTINGS)

    @property
    def name(self) -> str:
        return template_name(self.problem, self.lifting)


def template_name(problem: str, lifting: str | None = None) -> str:
    """File stem of a template set: ``wahba``, ``point-line``, ``range-only-z``, ``range-only-y``."""
    return f"{problem}-{lifting}" if lifting else problem


def _registration(rng, n_landmarks: int, noise: float, point_line: bool):
    """Random PPR / PLR instance in the Wahba convention (paper 001 eq 18: e = m~ - C m + t)."""
    pose = Pose(C=random_rotation(rng), t=rng.uniform(-3.0, 3.0, size=3))
    landmarks = rng.uniform(-1.0, 1.0, size=(n_landmarks, 3))
    points = landmarks @ pose.C.T - pose.t + noise * rng.normal(size=(n_landmarks, 3))
    if point_line:  # the measured point lies somewhere on a line of direction v through C m - t
        v = rng.normal(size=(n_landmarks, 3))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        points = points + rng.uniform(-1.0, 1.0, size=(n_landmarks, 1)) * v
        weights = np.eye(3)[None] - v[:, :, None] * v[:, None, :]
    else:
        weights = np.broadcast_to(np.eye(3), (n_landmarks, 3, 3)).copy()
    return pose, WahbaMeasurements(
        landmarks=landmarks, points=points, weights=weights, ids=np.arange(n_landmarks)
    )


def wahba_local_solve(meas, init):
    return gauss_newton_se3(meas, init=init).pose


def range_local_solve(meas_list, init):
    init = np.asarray(init, dtype=float)
    return np.stack([gauss_newton_range(m, init=init[n]).position for n, m in enumerate(meas_list)])


def make_spec(
    problem: str,
    lifting: str | None = None,
    n_positions: int | None = None,
    n_landmarks: int | None = None,
    noise: float | None = None,
) -> LearningSpec:
    """Spec for ``problem`` with the paper's toy sizes unless overridden."""
    if problem in ("wahba", "point-line"):
        if lifting not in (None, ""):
            raise ValueError(f"{problem} has no lifting option (got {lifting!r})")
        point_line = problem == "point-line"
        n_l = n_landmarks or (5 if point_line else 3)
        sigma = noise if noise is not None else (1e-3 if point_line else 1e-2)
        if n_l < 3:
            raise ValueError("registration needs at least 3 landmarks")
        lifter = WahbaLifter()
        return LearningSpec(
            problem=problem,
            lifting=None,
            lifter=lifter,
            groups=[VariableGroup(tuple(lifter.var_dims))],
            simulate=lambda rng: _registration(rng, n_l, sigma, point_line),
            local_solve=wahba_local_solve,
            setup_info={
                "n_landmarks": n_l,
                "noise": sigma,
                "weights": "I - v v^T (point-line)" if point_line else "I (point-point)",
            },
        )
    if problem == "range-only":
        lifting = lifting or "z"
        if lifting not in ("z", "y"):
            raise ValueError(f"range-only lifting must be 'z' or 'y', got {lifting!r}")
        n_p, n_a = n_positions or 3, n_landmarks or 10
        sigma = 1e-2 if noise is None else noise
        if n_a < 4:
            raise ValueError("range-only needs at least 4 anchors in 3-D")
        lifter = RangeOnlyLifter(n_positions=n_p, lifting=lifting, box=LEARNING_BOX)
        groups = [
            VariableGroup(("h", "x_0")),
            VariableGroup(("h", f"{lifting}_0")),
            VariableGroup(("h", "x_0", f"{lifting}_0")),
        ]
        return LearningSpec(
            problem=problem,
            lifting=lifting,
            lifter=lifter,
            groups=groups,
            simulate=lambda rng: lifter.simulate(rng, noise=sigma, n_anchors=n_a),
            local_solve=range_local_solve,
            setup_info={"n_positions": n_p, "n_landmarks": n_a, "noise": sigma, "box": lifter.box},
        )
    if problem == "stereo-2d":
        from autotight_ros.learning.stereo2d import (
            LIFTINGS,
            PIXEL_NOISE,
            Stereo2DLifter,
            random_landmarks,
        )

        lifting = lifting or "u"
        if lifting not in LIFTINGS:
            raise ValueError(f"stereo-2d lifting must be one of {LIFTINGS}, got {lifting!r}")
        n_l = n_landmarks or 3
        sigma = PIXEL_NOISE if noise is None else noise
        lifter = Stereo2DLifter(random_landmarks(np.random.default_rng(1234), n_l), lifting)
        return LearningSpec(
            problem=problem,
            lifting=lifting,
            lifter=lifter,
            groups=[VariableGroup(tuple(lifter.var_dims))],
            simulate=lambda rng: lifter.simulate(rng, noise=sigma),
            local_solve=lifter.local_solve,
            setup_info={
                "n_landmarks": n_l,
                "noise_normalised_px": sigma,
                "landmarks": lifter.landmarks.tolist(),
            },
            target="cost",
            mode="autotight",
        )
    if problem == "range-tls":
        from autotight_ros.problems.range_tls import RangeTLSLifter, tls_local_solve

        if lifting not in (None, ""):
            raise ValueError("range-tls has no lifting option (z and the indicators u_k)")
        n_a = n_landmarks or 4
        sigma = 1e-2 if noise is None else noise
        if n_a < 4:
            raise ValueError("range-tls needs at least 4 anchors")
        lifter = RangeTLSLifter(n_anchors=n_a, box=LEARNING_BOX)
        base = ("h", "x", "z")
        return LearningSpec(
            problem=problem,
            lifting=None,
            lifter=lifter,
            groups=[
                VariableGroup(base),
                VariableGroup(base + ("u_0",)),
                VariableGroup(base + ("u_0", "u_1")),
            ],
            simulate=lambda rng: lifter.simulate(rng, noise=sigma, outlier_fraction=0.25),
            local_solve=lambda meas, init: tls_local_solve(lifter, meas, init),
            setup_info={
                "n_landmarks": n_a,
                "noise": sigma,
                "outlier_fraction": 0.25,
                "box": lifter.box,
                "cbar2": lifter.cbar2,
            },
        )
    if problem in ("rppr", "rplr"):
        return _robust_registration_spec(problem, lifting, n_landmarks, noise)
    raise ValueError(f"unknown problem {problem!r}; choose one of {PROBLEMS}")


#: The six variable groups of table II for rPPR / rPLR (dimensions 91 105 325 120 351 703 of
#: table III); :data:`ROBUST_PAIR_GROUP` is the next one (the "..." of table II).
_TH = ("h", "t", "c")
ROBUST_GROUPS = (
    _TH,
    _TH + ("w_0",),
    _TH + ("z_0",),
    _TH + ("w_0", "w_1"),
    _TH + ("w_0", "z_0"),
    _TH + ("z_0", "z_1"),
)
ROBUST_PAIR_GROUP = _TH + ("w_0", "w_1", "z_0", "z_1")


def _robust_registration_spec(
    problem: str, lifting: str | None, n_landmarks: int | None, noise: float | None
) -> LearningSpec:
    """Robust point-point (rPPR, d = 3, N = 4) or point-line (rPLR, N = 6) registration, one
    outlier (tables II/III): inlier noise 1e-2 (1e0) and 1e-3 (1e-1)."""
    from autotight_ros.learning.tightness import LEARNING_SDP_SETTINGS_LARGE
    from autotight_ros.problems.registration_tls import (
        RegistrationTLSLifter,
        tls_registration_solve,
    )

    if lifting not in (None, ""):
        raise ValueError(f"{problem} has no lifting option (z_i = w_i theta)")
    point_line = problem == "rplr"
    n = n_landmarks or (6 if point_line else 4)
    sigma = noise if noise is not None else (1e-3 if point_line else 1e-2)
    out_sigma = 10.0 * sigma if point_line else 1.0
    if n < 4:
        raise ValueError(f"{problem} needs at least 4 matches (3 inliers and an outlier)")
    lifter = RegistrationTLSLifter(n_points=n, residual="point-line" if point_line else "point")
    return LearningSpec(
        problem=problem,
        lifting=None,
        lifter=lifter,
        groups=[VariableGroup(g) for g in ROBUST_GROUPS],
        simulate=lambda rng: lifter.simulate(
            rng, noise=sigma, n_outliers=1, outlier_noise=out_sigma
        ),
        local_solve=lambda meas, init: tls_registration_solve(lifter, meas, init),
        setup_info={
            "n_landmarks": n,
            "n_outliers": 1,
            "noise": sigma,
            "outlier_noise": out_sigma,
            "beta": lifter.beta,
            "box": lifter.box,
            "residual": lifter.residual,
        },
        target="cost",
        sdp_settings=LEARNING_SDP_SETTINGS_LARGE,
    )
