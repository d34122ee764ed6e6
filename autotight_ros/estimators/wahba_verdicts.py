"""Decisions on a certified Wahba pose (estimators/wahba.py, after ``SolverCore``; numbers from
the compiled local step or the certificate's H): covariance / observability of the information
L^T H L (paper 001 Lemma 1), the rotation-std and observability withdrawals and the units of
the certificate radius (docs/certificate-radius.md)."""

from __future__ import annotations

import math

import numpy as np

from autotight_ros.estimators import ambiguity
from autotight_ros.sdp import radius
from autotight_ros.sdp.covariance import FIM_RCOND, information_is_definite
from autotight_ros.types import Estimate, Status

#: certified poses need a Fisher information with lambda_min / lambda_max above this (conditioned
#: units): a global optimum of an unobservable problem is not a usable pose
OBSERVABILITY_RCOND = 1e-9
__all__ = [
    "FIM_RCOND",
    "OBSERVABILITY_RCOND",
    "finish_estimate",
    "information_verdict",
    "pose_checks",
    "wahba_radius_units",
]


def wahba_radius_units(scale: float, u: np.ndarray, lifted_radius: float) -> tuple[float, float]:
    """(metres, degrees) of a lifted radius, u = t'' - p_bar (:meth:`_WahbaAdapter.radius_units`)."""
    pos = scale * lifted_radius * math.sqrt(1.0 + float(u.dot(u)))  # dot: matmul's overhead
    return pos, radius.rotation_radius_deg(lifted_radius)


def information_verdict(
    ev_c0: float, ev_c_last: float, w_finite: bool, w0: float, w_last: float
) -> tuple[str, bool]:
    """(why there is no covariance or "", observable) from the extreme eigenvalues of the
    information L^T H L in conditioned units (ev_c) and in the caller's (w): observable iff
    lambda_min / lambda_max >= OBSERVABILITY_RCOND; a covariance iff w is finite and
    w_min > FIM_RCOND w_max > 0 (``sdp.covariance.information_is_definite``)."""
    observable = bool(ev_c_last > 0 and ev_c0 >= OBSERVABILITY_RCOND * ev_c_last)
    if not information_is_definite(w0, w_last, w_finite):
        return (
            f"no covariance: information matrix L^T H L is not positive definite "
            f"(eigs {w0:.3g}..{w_last:.3g})"
        ), observable
    return "", observable


def finish_estimate(
    est: Estimate,
    cov: np.ndarray | None,
    why: str,
    observable: bool,
    near_collinear: bool,
    thresholds,
    top_variance: float | None = None,
) -> None:
    """The one assembly of a Wahba estimate after its certificate, for both routes: the
    covariance (or why there is none, :func:`information_verdict`) and the withdrawals of
    :func:`pose_checks` (``top_variance``: the rotation block's largest eigenvalue when a kernel
    computed it with the covariance)."""
    if why:
        est.reason = (est.reason + "; " if est.reason else "") + why
    else:
        est.covariance = cov
    pose_checks(
        est,
        observable,
        near_collinear,
        thresholds,
        lambda: ambiguity.rotation_not_determined(est.covariance, thresholds, top_variance),
    )


def pose_checks(
    est: Estimate, observable: bool, near_collinear: bool, thresholds, rotation_std
) -> None:
    """Withdraw the certificate of ``est`` when the data do not determine the pose: rotation std
    above ``max_rotation_std_deg`` (``rotation_std()`` = ``ambiguity.rotation_not_determined``)
    or an unobservable information matrix."""
    if est.certified and observable:
        rot_std = rotation_std()
        if rot_std is not None:
            est.status, est.certified = Status.NOT_CERTIFIED, False
            line = (
                "landmarks (near-)collinear: rotation about their line is not determined"
                if near_collinear
                else "rotation not determined by the data"
            )
            est.reason = (est.reason + "; " if est.reason else "") + (
                f"{line} (rotation std {rot_std:.3g} deg > {thresholds.max_rotation_std_deg:g} deg)"
            )
    if est.certified and not observable:
        est.status, est.certified = Status.NOT_CERTIFIED, False
        est.reason = (est.reason + "; " if est.reason else "") + (
            "pose not observable: the information matrix L^T H L is (nearly) singular, "
            "the globally optimal cost does not pin down the pose"
        )
