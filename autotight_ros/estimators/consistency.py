"""Consistency of an optimum with the noise model: a chi-square test of the whitened residual.

At the optimum of a correctly weighted least-squares problem the cost
``J = sum_k e_k^T Sigma_k^-1 e_k`` is chi-square distributed with ``dof = n_residuals -
n_parameters`` degrees of freedom (to first order): 3N - 6 for stereo Wahba (paper 001 eq 18,
N landmarks, 3 residuals each, 6 pose parameters), N - 3 for range-only (N ranges, 3 position
parameters; paper 000 eq 26 with the range noise sigma_k). A pose is *consistent* when
``J <= chi2.ppf(level, dof)``; it is *trusted* when it is certified and consistent.

The statistic is computed here from the measurements and the estimate alone (it shares no code
with the estimators' cost matrices): Wahba residual ``e_k = C m_k - t - p_k`` weighted by
``W_k``; range residual ``(r_k - |x - a_k|) / sigma_k``. When no dof is left (N = 2 Wahba,
N = 3 range) or the range noise is unknown the test cannot run: ``consistent`` is None (not
known, hence not trusted) with ``chi2_bound = inf`` and the reason says so.

Stereo facades test in pixel space instead (``estimators/pixel_consistency.py``, 4N - 6 dof):
the triangulated-point residual is not chi-square distributed at small disparity.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np
from scipy.stats import chi2 as _chi2

from autotight_ros.types import Estimate, RangeMeasurements, WahbaMeasurements

DEFAULT_CONSISTENCY_LEVEL = 0.999
UNTESTABLE_NOTE = "consistency not testable (no degrees of freedom or no noise model)"
INCONSISTENT_NOTE = "inconsistent with the noise model"


def chi2_bound(dof: int, level: float = DEFAULT_CONSISTENCY_LEVEL) -> float:
    """Upper ``level`` quantile of chi-square(dof); inf when dof <= 0."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"consistency_level must lie in (0, 1), got {level}")
    return _chi2_quantile(int(dof), float(level)) if dof > 0 else math.inf


@functools.lru_cache(maxsize=4096)
def _chi2_quantile(dof: int, level: float) -> float:
    """``scipy.stats.chi2.ppf(level, dof)``, memoised: the same few (dof, level) pairs recur
    every frame and scipy's distribution machinery costs ~50 us per call."""
    return float(_chi2.ppf(level, dof))


def wahba_dof(n: int) -> int:
    return 3 * int(n) - 6


def pixel_dof(n: int) -> int:
    """4 pixels per landmark (eq 38), 6 pose parameters."""
    return 4 * int(n) - 6


def range_dof(n: int) -> int:
    return int(n) - 3


def wahba_chi2(meas: WahbaMeasurements, C: np.ndarray, t: np.ndarray) -> float:
    """sum_k e_k^T W_k e_k with e_k = C m_k - t - p_k (paper 001 eq 18 at the pose (C, t))."""
    e = (
        np.asarray(meas.landmarks, float) @ np.asarray(C, float).T
        - np.asarray(t, float)
        - np.asarray(meas.points, float)
    )
    return float(np.einsum("ki,kij,kj->", e, np.asarray(meas.weights, float), e))


def range_chi2(meas: RangeMeasurements, position: np.ndarray) -> float | None:
    """sum_k ((r_k - |x - a_k|) / sigma_k)^2; None when the sigmas are unknown or not > 0."""
    if meas.sigmas is None:
        return None
    s = np.asarray(meas.sigmas, float).reshape(-1)
    if len(s) != len(meas.ranges) or not np.all(np.isfinite(s)) or not np.all(s > 0):
        return None
    pred = np.linalg.norm(
        np.asarray(meas.anchors, float) - np.asarray(position, float).reshape(1, 3), axis=1
    )
    return float(np.sum(((np.asarray(meas.ranges, float) - pred) / s) ** 2))


def apply_test(
    estimate: Estimate, chi2_value: float | None, dof: int, level: float = DEFAULT_CONSISTENCY_LEVEL
) -> Estimate:
    """Fill ``estimate.chi2``, ``chi2_bound``, ``chi2_dof``, ``consistent`` (in place); the reason
    names an inconsistent or untestable pose. Estimates without a pose are left untouched."""
    if not estimate.ok:
        return estimate
    bound = chi2_bound(dof, level)
    estimate.chi2_dof = int(dof)
    if chi2_value is None or not math.isfinite(chi2_value) or not math.isfinite(bound):
        estimate.chi2 = math.nan if chi2_value is None else float(chi2_value)
        estimate.chi2_bound, estimate.consistent = math.inf, None
        add_note(estimate, f"{UNTESTABLE_NOTE}: not trusted")
        return estimate
    estimate.chi2, estimate.chi2_bound = float(chi2_value), bound
    estimate.consistent = bool(chi2_value <= bound)
    if not estimate.consistent:
        add_note(
            estimate,
            f"{INCONSISTENT_NOTE} (chi2 {chi2_value:.4g} > {bound:.4g}, dof {dof}, "
            f"level {level:g})",
        )
    return estimate


def check_wahba(
    estimate: Estimate, meas: WahbaMeasurements, level: float = DEFAULT_CONSISTENCY_LEVEL
) -> Estimate:
    if estimate.ok and estimate.pose is not None:
        apply_test(
            estimate,
            wahba_chi2(meas, estimate.pose.C, estimate.pose.t),
            wahba_dof(len(meas)),
            level,
        )
    return estimate


def check_range(
    estimate: Estimate, meas: RangeMeasurements, level: float = DEFAULT_CONSISTENCY_LEVEL
) -> Estimate:
    """Chi-square test of the fix, then (when it passes) the leave-one-anchor-out test
    (:func:`range_leave_one_out`): one range that the other anchors do not predict makes the fix
    inconsistent, the reason names the anchor."""
    if estimate.ok and estimate.position is not None:
        apply_test(estimate, range_chi2(meas, estimate.position), range_dof(len(meas)), level)
        if estimate.consistent:
            worst = range_leave_one_out(meas, estimate.position, level)
            if worst is not None:
                note_leave_one_out(estimate, worst, meas.ids, level, len(meas))
    return estimate


#: reason of a range (or tag) that the rest of the measurements do not predict
LOO_NOTE = "leave-one-out"
#: leverage h_kk above which the other anchors do not determine the fix along range k
LEVERAGE_MAX = 1.0 - 1e-9


class LooFailure(NamedTuple):
    """The worst anchor of :func:`leave_one_out`: its index, t^2 (inf when not testable), bound."""

    anchor: int
    t2: float
    bound: float


def leave_one_out(
    anchors, ranges, sigmas, position, level: float = DEFAULT_CONSISTENCY_LEVEL, dim: int = 3
) -> LooFailure | None:
    """The leave-one-anchor-out test of a range fix in ``dim`` unknowns (3: the position; 2:
    the horizontal position at a declared tag height, whose z is fixed), or None when it passes
    or does not apply (fewer than ``dim + 2`` ranges: with ``dim + 1`` the others fix the
    position exactly and the test is the chi-square test itself).

    At the fix x (linearised there: whitened Jacobian J with rows g_k^T / sigma_k, g_k the
    first ``dim`` entries of the unit vector from a_k to x, whitened residual e) the externally
    studentised deleted residual of anchor k is ``t_k^2 = e_k^2 / (1 - h_kk)``, h the hat matrix
    ``J (J^T J)^-1 J^T`` (exact for a linear model: the range minus its prediction by the fix of
    the other anchors, over that prediction's variance ``sigma_k^2 + g_k^T S_-k g_k``); above the
    chi-square(1) quantile at ``1 - (1 - level) / N`` (Bonferroni over the N anchors) it fails.

    Not testable is a failure (t^2 = inf): a leverage ``h_kk >= LEVERAGE_MAX`` (the other anchors
    do not fix the position along range k, so an error of that range moves the fix unseen by
    every test), a singular J^T J, or a fix at an anchor. ``sigmas`` are the residuals' stds
    (the effective ones of a height fix)."""
    A = np.asarray(anchors, float).reshape(-1, 3)
    r = np.asarray(ranges, float).reshape(-1)
    s = np.asarray(sigmas, float).reshape(-1)
    n = len(r)
    if n < dim + 2 or len(s) != n or not (np.all(np.isfinite(s)) and np.all(s > 0)):
        return None
    bound = chi2_bound(1, 1.0 - (1.0 - level) / n)
    x = np.asarray(position, float).reshape(3)
    d = x[None, :] - A
    rho = np.linalg.norm(d, axis=1)
    if not (np.all(np.isfinite(rho)) and np.all(rho > 0)):
        return LooFailure(int(np.argmin(np.where(np.isfinite(rho), rho, -1.0))), math.inf, bound)
    J = (d / (rho * s)[:, None])[:, :dim]
    e = (r - rho) / s
    try:
        h = np.einsum("ki,ij,kj->k", J, np.linalg.inv(J.T @ J), J)
    except np.linalg.LinAlgError:
        return LooFailure(0, math.inf, bound)
    ok = h < LEVERAGE_MAX
    if not np.all(ok):
        return LooFailure(int(np.argmin(ok)), math.inf, bound)
    t2 = e * e / (1.0 - h)
    k = int(np.argmax(t2))
    return LooFailure(k, float(t2[k]), bound) if t2[k] > bound else None


def range_leave_one_out(
    meas: RangeMeasurements, position: np.ndarray, level: float = DEFAULT_CONSISTENCY_LEVEL
) -> LooFailure | None:
    """:func:`leave_one_out` of a 3-D fix (needs at least 4 other anchors and known sigmas)."""
    if meas.sigmas is None:
        return None
    return leave_one_out(meas.anchors, meas.ranges, meas.sigmas, position, level, 3)


def note_leave_one_out(
    estimate: Estimate, fail: LooFailure, ids, level: float, n: int, context: str = ""
) -> None:
    """Mark ``estimate`` inconsistent (not trusted) for ``fail`` and name the anchor."""
    k, t2, bound = fail
    name = int(np.asarray(ids).reshape(-1)[k]) if ids is not None else k
    estimate.consistent = False
    if math.isinf(t2):
        text = (
            f"{LOO_NOTE} not testable (anchor {name}: the other anchors do not fix the "
            f"position along its range{context}); not trusted"
        )
    else:
        text = (
            f"{INCONSISTENT_NOTE}: {LOO_NOTE} (anchor {name}: deleted residual^2 {t2:.3g} > "
            f"{bound:.3g}, level {level:g} over {n} anchors{context})"
        )
    add_note(estimate, text)


def add_note(estimate: Estimate, note: str) -> None:
    """Append ``note`` to ``estimate.reason`` ("; "-separated)."""
    estimate.reason = f"{estimate.reason}; {note}" if estimate.reason else note
