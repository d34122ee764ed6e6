"""NLOS-robust certified range-only fix: a consensus front end over anchors (paper 000 VI-D).

Model: ``r_k = |x - a_k| + e_k``, ``e_k ~ N(0, sigma_k^2)`` for inliers (line of sight, after the
per-anchor calibration); a non-line-of-sight range is *longer* than the geometry allows
(``e_k >> 0``). The truncated-least-squares cost of paper 000 eq (36),
``sum_k min(e_k^2 / sigma_k^2, cbar^2)``, is minimised here by its combinatorial form: the inlier
set is chosen among anchor subsets, and the fix of the chosen inliers is then the certified
least-squares fix of :class:`~autotight_ros.estimators.range.RangeLocalizer` (certificate, radius,
mirror rule, consistency test, covariance on the inlier set only).

Search (:class:`RobustRangeLocalizer`): 1. every anchor; if that fix is consistent (chi-square at
the estimator's ``consistency_level``) and every range lies within its one-range gate, it is the
answer (``robust = consensus``, no outlier).
2. Otherwise leave-k-out for k = 1, 2, ... up to ``max_outlier_fraction`` x N while at least
``min_inliers`` remain (exhaustive while the subsets number at most ``max_subsets``; seeded
RANSAC over minimal 4-anchor sets beyond), each subset fitted by a batched Gauss-Newton. Among the
subsets that pass the chi-square gate (and keep every range within, reject every range outside
its one-range gate ``range_gate_level``, cbar^2 = its chi2(1) quantile; with ``nlos_only``, the
default, every rejected range must be too long, as NLOS ranges are), those whose rejected ranges
are all too long come first, then the lowest TLS cost (eq 36: inlier chi-square + k cbar^2).
3. The certified, consistent fix of those inliers is published (unless a leave-one-out subset of
the inliers is consistent with a position more than ``unique_m`` away: then it is ambiguous, not
trusted, and the reason says so) with ``robust = consensus``, ``outlier_ids`` and
``n_outliers``; when no subset passes, the all-anchor fix is returned *untrusted* with
``robust = none`` and the reason
says so (never a silent fallback). The covariance of a robust fix is multiplied by the a
posteriori variance factor max(1, chi2 / dof) of its inliers (:func:`variance_factor`). The
certificate's scope is the fix of the inlier set: it proves that position is the global
least-squares optimum of those ranges, not that the inlier set is the TLS-optimal one
(``problems/range_tls.py`` is the relaxation that would certify that; it is not tight at the
sizes measured, docs/range-robust.md).
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np

from autotight_ros.estimators import trust
from autotight_ros.estimators.ambiguity import mirror_through_plane
from autotight_ros.estimators.consistency import add_note as _note
from autotight_ros.estimators.consistency import chi2_bound
from autotight_ros.estimators.range import RangeLocalizer, first_of_each
from autotight_ros.estimators.range_height import (
    HeightRangeLocalizer,
    TagHeight,
    effective_sigmas,
    fit_horizontal,
    height_ambiguity,
    leave_one_out_shift_height,
    newton_2d,
)
from autotight_ros.kernels.range_consensus import fit_masks as _fit_masks
from autotight_ros.kernels.range_consensus import levenberg_marquardt
from autotight_ros.types import Estimate, Status

ROBUST_TLS = "tls-certified"
ROBUST_CONSENSUS = "consensus"
ROBUST_NONE = "none"
CHI2_3_99 = 11.344866730144373  # chi2(3) 0.99 quantile: the published 99 % ellipse
SUBSET_CHECKS = ("rejected", "always", "never")


@dataclass(frozen=True)
class RobustRangeConfig:
    """Consensus settings (module docstring)."""

    enabled: bool = True
    max_outlier_fraction: float = 0.4
    min_inliers: int = 5  # inliers kept at least (2 chi-square dof) ...
    small_window: int = 8  # ... and one more below this many ranges (see _kmax)
    max_subsets: int = 2000  # exhaustive leave-k-out up to this many subsets in all
    ransac_iterations: int = 300
    max_certify: int = 3  # certified solves tried on the best subsets
    range_gate_level: float = 0.99  # one range: |e_k| / sigma_k within the chi2(1) quantile
    unique_m: float = 1.0  # a consistent leave-one-out fix this far away: ambiguous
    nlos_only: bool = True  # reject only ranges that are too long (NLOS), never short ones
    seed: int = 0
    position_sigma_m: float = 0.0  # position-level error floor added to every covariance
    # a trusted fix's 99 % ellipse must lie within this many metres (0: no such gate); with
    # ``uncalibrated`` the ellipse of the fix with one common range offset unknown
    # (offset_free_semi_axis: no per-anchor calibration removed the antenna delay)
    max_error_m: float = 0.0
    uncalibrated: bool = False
    # the gate bounds semi-axis + the largest leave-one-range-out shift of the fix (an NLOS
    # range the gates let through moves the fix; the ellipse does not model it); off by
    # default: on STAR-loc it cost 20-77 % of the trusted fixes (docs/range-robust.md)
    influence_gate: bool = False
    # a trusted fix is tested against the window with two anchors' ranges exchanged (a map with
    # two ids swapped, :func:`swap_alternative`; off by default: a symmetric anchor layout admits
    # that swap, on STAR-loc it refused 15 % more fixes) and, when the consensus rejected ranges,
    # against every other subset explanation within cbar^2 of its cost
    # (``trust.assess_range_subsets``); a consistent alternative elsewhere widens the
    # covariance, and ``max_error_m`` then decides
    swap_check: bool = False
    # the subset test on: "rejected" fixes that rejected ranges, "always" every trusted fix (as
    # EstimatorConfig.range_subset_check), "never"
    subset_check: str = "rejected"
    # a declared tag height [m] and its std (NaN: none): the d = 2 certified fix of
    # ``estimators.range_height`` replaces the 3-D one (no consensus search then)
    tag_height_m: float = math.nan
    tag_height_sigma_m: float = 0.1

    def __post_init__(self) -> None:
        if not math.isnan(self.tag_height_m):
            TagHeight(self.tag_height_m, self.tag_height_sigma_m)  # its checks
        if not 0.0 <= self.max_outlier_fraction < 0.5:
            raise ValueError("max_outlier_fraction must lie in [0, 0.5)")
        if self.subset_check not in SUBSET_CHECKS:
            raise ValueError(f"subset_check must be one of {SUBSET_CHECKS}")
        if self.min_inliers < 4:
            raise ValueError("min_inliers must be >= 4 (a unique 3-D fix)")
        if not 0.0 < self.range_gate_level < 1.0:
            raise ValueError("range_gate_level must lie in (0, 1)")
        for name in ("position_sigma_m", "max_error_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0")
        if self.max_subsets < 1 or self.ransac_iterations < 1 or self.max_certify < 1:
            raise ValueError("max_subsets, ransac_iterations and max_certify must be >= 1")


# ----------------------------------------------------------------------------- batched fits
def fit_subsets(
    anchors: np.ndarray,
    ranges: np.ndarray,
    sigmas: np.ndarray,
    masks: np.ndarray,
    start: np.ndarray | None = None,
    iterations: int = 8,
):
    """Weighted range least squares ``min sum_k m_k ((r_k - |x - a_k|) / sigma_k)^2`` for every
    row of ``masks`` (M, N) at once: linear trilateration start (and ``start`` when given, the
    better one kept), then Levenberg-Marquardt. Returns (positions (M, 3), chi2 (M,),
    normalised residuals (M, N) of *every* anchor at each position)."""
    A, r, s = (np.ascontiguousarray(v, dtype=float) for v in (anchors, ranges, sigmas))
    # one compiled call: trilateration start, LM, residuals (kernels/range_consensus.py; its
    # numpy transcription is test/numpy_oracles.fit_subsets)
    has = start is not None
    st = np.ascontiguousarray(start, dtype=float).reshape(3) if has else np.zeros(3)
    return _fit_masks(
        A, r, s, np.ascontiguousarray(masks, dtype=np.bool_), st, has, int(iterations)
    )


def warm_up() -> float:
    """Compile / load the subset-fit and tag-height kernels (seconds taken), so the first NLOS
    window of a node does not pay for them."""
    import time

    t0 = time.perf_counter()
    a = np.array([[0.0, 0, 0], [4, 0, 0], [0, 4, 0], [0, 0, 3], [4, 4, 2]])
    r = np.linalg.norm(a - np.array([1.0, 1.0, 1.0]), axis=1)
    fit_subsets(a, r, np.full(5, 0.1), np.ones((2, 5), dtype=bool), np.zeros(3))
    # the kernels of a declared tag height (estimators/range_height.py): d = 2 Newton and the
    # horizontal fits of its leave-one-out tests
    fit_horizontal(a, r, np.full(5, 0.1), 1.0, np.zeros(2))
    newton_2d(np.eye(4), np.zeros(2))
    return time.perf_counter() - t0


@functools.lru_cache(maxsize=256)
def leave_k_out(n: int, k: int) -> np.ndarray:
    """(C(n, k), n) read-only masks, every way of leaving k of n out (itertools order)."""
    masks = np.ones((math.comb(n, k), n), dtype=bool)
    for row, drop in enumerate(itertools.combinations(range(n), k)):
        masks[row, list(drop)] = False
    masks.setflags(write=False)
    return masks


def tls_cost(anchors, ranges, sigmas, position, cbar2: float) -> float:
    """Paper 000 eq (36) for ranges: sum_k min(((r_k - |x - a_k|) / sigma_k)^2, cbar^2)."""
    e = (
        np.asarray(ranges, float)
        - np.linalg.norm(
            np.asarray(anchors, float) - np.asarray(position, float).reshape(1, 3), axis=1
        )
    ) / np.asarray(sigmas, float)
    return float(np.sum(np.minimum(e * e, cbar2)))


# ----------------------------------------------------------------------------- front end
class RobustRangeLocalizer:
    """``localize(anchor_ids, ranges, stamp, sigmas) -> Estimate`` like :class:`RangeLocalizer`,
    with the consensus front end of the module docstring; ``estimate.robust`` and
    ``estimate.outlier_ids`` state what it did."""

    def __init__(self, base: RangeLocalizer, config: RobustRangeConfig | None = None):
        self.config = config or RobustRangeConfig()
        self.height: TagHeight | None = None
        if not math.isnan(self.config.tag_height_m):
            self.height = TagHeight(self.config.tag_height_m, self.config.tag_height_sigma_m)
            base = HeightRangeLocalizer(base.map, self.height, base.config)
        self.base = base
        self.level = float(base.config.consistency_level)
        self.gate1 = chi2_bound(1, self.config.range_gate_level)  # one range, squared
        self._rng = np.random.default_rng(self.config.seed)

    @property
    def map(self):
        return self.base.map

    @property
    def estimator(self):
        return self.base.estimator

    def localize(self, anchor_ids, ranges, stamp: float | None = None, sigmas=None) -> Estimate:
        est = self._localize(anchor_ids, ranges, stamp, sigmas)
        if self.config.enabled:
            variance_factor(est)
        add_position_floor(est, self.config.position_sigma_m)
        if self.config.max_error_m > 0.0 and est.trusted:
            self._error_gate(est, anchor_ids, ranges, sigmas)
        if self.config.enabled and est.trusted and self.config.swap_check:
            self._swap_gate(est, anchor_ids, ranges, sigmas)
        sub = self.config.subset_check
        if self.config.enabled and (self.base.config.range_subset_check or sub == "always"):
            # another subset consistent elsewhere: not trusted (trust.py)
            trust.assess_range_subsets(est, self, anchor_ids, ranges, sigmas)
        elif self.config.enabled and sub == "rejected" and est.outlier_ids:
            # the fix rejected ranges: another subset whose eq 36 cost is within cbar^2 of the
            # fix's explains the window about as well
            trust.assess_range_subsets(est, self, anchor_ids, ranges, sigmas, self.gate1)
        return est

    def _swap_gate(self, est: Estimate, anchor_ids, ranges, sigmas) -> None:
        """A consistent fit of the window with two anchors' ranges exchanged, distinct from the
        fix (:func:`swap_alternative`): the covariance is widened to hold it (``+ d d^T``) and
        the fix stays trusted only when the widened 99 % ellipse lies within ``max_error_m``
        (without that gate: not trusted); the reason names the pair."""
        data = self._clean(anchor_ids, ranges, sigmas)
        if data is None or est.position is None or self.height is not None:
            return
        ids, A, r, s = data
        x = np.asarray(est.position, float).reshape(3)
        cost = tls_cost(A, r, s, x, self.gate1) + self.gate1  # the fix's eq 36 cost + cbar^2
        other = swap_alternative(A, r, s, x, est.covariance, self.level, self.config.unique_m, cost)
        if other is None:
            return
        i, j, x2 = other
        d = x2 - x
        what = (
            f"ambiguous: with the ranges of anchors {int(ids[i])} and {int(ids[j])} exchanged "
            f"(two ids swapped in the map) the window is consistent at "
            f"{np.round(x2, 3).tolist()}, {np.linalg.norm(d):.2f} m away"
        )
        limit = self.config.max_error_m
        if est.covariance is not None and limit > 0.0:
            est.covariance = np.asarray(est.covariance, float) + np.outer(d, d)
            semi = ellipse_semi_axis(est.covariance)
            if semi <= limit:
                _note(est, f"{what}: covariance widened to hold it")
                return
            what = (
                f"{what}: the 99 % ellipse of the covariance widened to hold it reaches "
                f"{semi:.2f} m > max_error_m {limit:g} m"
            )
        est.confident = False
        _note(est, f"{what}; not trusted")

    def _error_gate(self, est: Estimate, anchor_ids, ranges, sigmas) -> None:
        """Not trusted (``confident = False``, reason) when the fix's 99 % ellipse (published
        covariance; uncalibrated: with a common range offset unknown) reaches beyond
        ``max_error_m``."""
        limit = self.config.max_error_m
        if self.config.uncalibrated:
            data = self._clean(anchor_ids, ranges, sigmas)
            if data is None:
                return
            ids, A, _, s = data
            keep = ~np.isin(ids, np.asarray(est.outlier_ids or [], dtype=np.int64))
            x = np.asarray(est.position, float)
            if self.height is not None:
                semi = offset_free_semi_axis(A[keep], s[keep], x, self.height.sigma_m)
            else:
                semi = offset_free_semi_axis(A[keep], s[keep], x)
            what = "with a common range offset unknown (no calibration file) the 99 % ellipse"
        else:
            semi = ellipse_semi_axis(est.covariance)
            what = "the 99 % ellipse of the covariance"
        if not semi <= limit:
            est.confident = False
            _note(est, f"{what} reaches {semi:.2f} m > max_error_m {limit:g} m; not trusted")
            return
        if self.config.influence_gate:
            self._influence_gate(est, anchor_ids, ranges, sigmas, semi)

    def _influence_gate(self, est: Estimate, anchor_ids, ranges, sigmas, semi: float) -> None:
        """Not trusted when the 99 % semi-axis of the published covariance + the largest shift of
        the fix when one inlier range *longer than the other inliers predict* is left out exceeds
        ``max_error_m``: an NLOS range (too long) inside every gate biases the fix along its weak
        axis, an error the ellipse does not contain; dropping it undoes about that shift
        (:func:`leave_one_out_shift`). Without a calibration file the offset-free semi-axis has
        been gated before (``semi``). With fewer than 5 inliers no range can be left out (the
        chi-square has 1 dof: one NLOS range is not detectable), so the bound is untestable and
        the fix is not trusted."""
        data = self._clean(anchor_ids, ranges, sigmas)
        if data is None or est.position is None:
            return
        ids, A, r, s = data
        keep = ~np.isin(ids, np.asarray(est.outlier_ids or [], dtype=np.int64))
        if self.height is not None:
            self._influence_gate_height(est, ids[keep], A[keep], r[keep], s[keep])
            return
        if int(keep.sum()) < 5:
            est.confident = False
            _note(
                est,
                f"error bound: {int(keep.sum())} inlier ranges leave none out to test "
                "(influence_gate needs >= 5); not trusted",
            )
            return
        x = np.asarray(est.position, float)
        shift, k = leave_one_out_shift(A[keep], r[keep], s[keep], x, nlos_only=True)
        published = ellipse_semi_axis(est.covariance)
        limit = self.config.max_error_m
        if not published + shift <= limit:
            est.confident = False
            who = int(ids[keep][k]) if k >= 0 else -1
            _note(
                est,
                f"error bound: 99 % semi-axis {published:.2f} m + leave-one-out shift "
                f"{shift:.2f} m (without anchor {who}, a range longer than the others predict) "
                f"> max_error_m {limit:g} m; not trusted",
            )

    def _height_unique(self, est: Estimate, data) -> None:
        """Not trusted when a leave-one-out subset is consistent with a position more than
        ``unique_m`` away (``range_height.height_ambiguity``), the reason names it."""
        assert self.height is not None
        ids, A, r, s = data
        x = np.asarray(est.position, float)
        se = effective_sigmas(r, s, x[2] - A[:, 2], self.height.sigma_m)
        other = height_ambiguity(A, r, se, x, self.config.unique_m, self.level)
        if other is None:
            return
        k, x2 = other
        est.status, est.certified = Status.NOT_CERTIFIED, False
        _note(
            est,
            f"ambiguity: without anchor {int(ids[k])} the other ranges are consistent with "
            f"{np.round(x2, 3).tolist()}, {np.linalg.norm(x2 - x):.2f} m away; not trusted",
        )

    def _influence_gate_height(self, est: Estimate, ids, A, r, s) -> None:
        """:meth:`_influence_gate` of a height fix: the d = 2 leave-one-out shift (>= 4
        ranges: 3 remain for the 2 unknowns)."""
        assert self.height is not None
        x = np.asarray(est.position, float)
        if len(r) < 4:
            est.confident = False
            _note(est, f"error bound: {len(r)} ranges leave none out to test; not trusted")
            return
        se = effective_sigmas(r, s, x[2] - A[:, 2], self.height.sigma_m)
        shift, k = leave_one_out_shift_height(A, r, se, x, nlos_only=True)
        published = ellipse_semi_axis(est.covariance)
        limit = self.config.max_error_m
        if not published + shift <= limit:
            est.confident = False
            who = int(ids[k]) if k >= 0 else -1
            _note(
                est,
                f"error bound: 99 % semi-axis {published:.2f} m + leave-one-out shift "
                f"{shift:.2f} m (without anchor {who}) > max_error_m {limit:g} m; not trusted",
            )

    def _localize(self, anchor_ids, ranges, stamp, sigmas) -> Estimate:
        cfg = self.config
        data = self._clean(anchor_ids, ranges, sigmas)
        if self.height is not None:  # the d = 2 fix of every range, no consensus search
            fix = self.base.localize(anchor_ids, ranges, stamp=stamp, sigmas=sigmas)
            if fix.trusted and data is not None:
                self._height_unique(fix, data)
            fix.robust = ROBUST_CONSENSUS if (cfg.enabled and fix.trusted) else ROBUST_NONE
            return fix
        data = data if cfg.enabled else None
        est = None
        if data is not None and len(data[2]) > cfg.min_inliers:
            # pre-screen by the compiled fit of every anchor: a window whose fit fails the
            # chi-square or a one-range gate goes to the search at once, and the certified
            # all-anchor fix is solved only if a fallback below needs it
            ids, A, r, s = data
            X, chi2, res = fit_subsets(A, r, s, np.ones((1, len(r)), dtype=bool))
            clean = chi2[0] <= chi2_bound(len(r) - 3, self.level)
            start = X[0]
            if clean and float(np.max(res[0] * res[0])) <= self.gate1:
                start = None
        else:
            start = None
        if start is None:
            est = self.base.localize(anchor_ids, ranges, stamp=stamp, sigmas=sigmas)
            if not cfg.enabled or not est.ok:
                est.robust = ROBUST_NONE
                return est
            if est.consistent is None or data is None:
                est.robust = ROBUST_NONE
                _note(est, "robust: no range sigmas, the consensus cannot gate")
                return est
            ids, A, r, s = data
            start = np.asarray(est.position, float).reshape(3)
            e_all = (r - np.linalg.norm(A - start.reshape(1, 3), axis=1)) / s
            if est.consistent and float(np.max(e_all * e_all)) <= self.gate1:
                # every range within its gate: nothing to reject; the fix stands as it is
                est.robust = ROBUST_CONSENSUS if est.trusted else ROBUST_NONE
                self._mirror_note(est, anchor_ids, ranges, sigmas)
                return est
        n_rej = len(np.asarray(anchor_ids).reshape(-1)) - len(ids)
        best = self._search(A, r, s, start)
        first = None
        for mask, res in best[: cfg.max_certify]:
            e = self.base.localize(ids[mask], r[mask], stamp=stamp, sigmas=s[mask])
            drop = ~mask
            e.robust = ROBUST_CONSENSUS
            e.outlier_ids = [int(i) for i in ids[drop]]
            e.n_rejected = n_rej
            extra = ", ".join(
                f"{int(i)}: {res[k] * s[k]:+.2f} m" for k, i in zip(np.flatnonzero(drop), ids[drop])
            )
            _note(
                e,
                f"consensus: {int(drop.sum())} of {len(ids)} ranges rejected as outliers "
                f"(anchor: residual {extra}); certificate and covariance on the "
                f"{int(mask.sum())} inliers",
            )
            if e.trusted:
                other = self._not_unique(A, r, s, mask, np.asarray(e.position, float))
                if other is None:
                    return e
                k, x2 = other
                e.status, e.certified = Status.NOT_CERTIFIED, False
                _note(
                    e,
                    f"consensus ambiguity: without anchor {int(ids[k])} the other inliers "
                    f"are consistent with {np.round(x2, 3).tolist()}, "
                    f"{np.linalg.norm(x2 - e.position):.2f} m away; not trusted",
                )
            first = e if first is None else first
        if first is not None and first.ok:  # inliers found, their fix is not trusted: say why
            self._mirror_note(first, ids[best[0][0]], r[best[0][0]], s[best[0][0]])
            return first
        if est is None:  # the pre-screen skipped it: the certified fix of every anchor now
            est = self.base.localize(anchor_ids, ranges, stamp=stamp, sigmas=sigmas)
            if not est.ok or est.consistent is None:
                est.robust = ROBUST_NONE
                return est
        if est.trusted:  # consistent; no subset explains the large range better
            est.robust = ROBUST_CONSENSUS
            self._mirror_note(est, anchor_ids, ranges, sigmas)
            return est
        est.robust = ROBUST_NONE
        kmax = self._kmax(len(r))
        _note(
            est,
            f"robust: no subset of >= {len(r) - kmax} of {len(r)} ranges is consistent "
            f"(chi2 level {self.level:g}); not trusted",
        )
        return est

    # -- helpers -----------------------------------------------------------------------------
    def _clean(self, anchor_ids, ranges, sigmas):
        """(ids, anchors, ranges, sigmas) of the usable ranges, as RangeLocalizer keeps them."""
        if sigmas is None:
            return None
        ids = np.asarray(anchor_ids).reshape(-1).astype(np.int64)
        r = np.asarray(ranges, dtype=float).reshape(-1)
        s = np.asarray(sigmas, dtype=float).reshape(-1)
        if len(s) != len(r) or len(ids) != len(r):
            return None
        A, keep = self.map.lookup(ids)
        keep = keep & np.isfinite(r) & (r > 0) & np.isfinite(s) & (s > 0)
        keep &= first_of_each(ids)
        return ids[keep], np.asarray(A, float)[keep], r[keep], s[keep]

    def _not_unique(self, A, r, s, mask, x):
        """(index, position) of a leave-one-out subset of the inliers whose own fix is consistent
        and farther than ``unique_m`` from ``x`` (a different explanation of the same ranges,
        e.g. an NLOS range kept in a small inlier set); None when the fix is unique."""
        inl = np.flatnonzero(mask)
        if len(inl) - 1 < 4:
            return None
        masks = np.repeat(mask[None], len(inl), axis=0)
        masks[np.arange(len(inl)), inl] = False
        X, chi2, _ = fit_subsets(A, r, s, masks, x)
        bound = chi2_bound(len(inl) - 1 - 3, self.level)
        far = np.linalg.norm(X - x[None], axis=1) > self.config.unique_m
        bad = np.flatnonzero(far & (chi2 <= bound))
        return None if not len(bad) else (int(inl[bad[0]]), X[bad[0]])

    def _kmax(self, n: int) -> int:
        """Most ranges rejected: floor(max_outlier_fraction n), keeping ``min_inliers`` (one
        more below ``small_window`` ranges: with 6-7 ranges and two NLOS, a 5-range set keeps one
        and fits it consistently, 1.8-4.5 m off in the oracle run of docs/range-robust.md)."""
        keep = self.config.min_inliers + (1 if n < self.config.small_window else 0)
        return max(0, min(math.floor(self.config.max_outlier_fraction * n + 1e-9), n - keep))

    def _search(self, A, r, s, start) -> list[tuple[np.ndarray, np.ndarray]]:
        """Inlier masks that pass the chi-square gate, best first, with their residuals."""
        n, kmax = len(r), self._kmax(len(r))
        total = sum(math.comb(n, k) for k in range(1, kmax + 1))
        if kmax == 0:
            return []
        if total > self.config.max_subsets:
            return self._ransac(A, r, s, kmax)
        found = []  # (TLS cost: inlier chi2 + k cbar^2, not NLOS-like, chi2, mask, residuals)
        for k in range(1, kmax + 1):
            masks = leave_k_out(n, k)
            _, chi2, res = fit_subsets(A, r, s, masks, start)
            sq = res * res
            inl_ok = np.all(np.where(masks, sq, 0.0) <= self.gate1, axis=1)
            out_ok = np.all(np.where(masks, np.inf, sq) > self.gate1, axis=1)
            if self.config.nlos_only:
                out_ok &= np.all(np.where(masks, 1.0, res) > 0.0, axis=1)
            passing = np.flatnonzero((chi2 <= chi2_bound(n - k - 3, self.level)) & inl_ok & out_ok)
            for i in passing:
                nlos = bool(np.all(res[i][~masks[i]] > 0))
                found.append(
                    (float(chi2[i]) + k * self.gate1, not nlos, float(chi2[i]), masks[i], res[i])
                )
            # a subset with more rejections costs at least (k + 1) cbar^2 (eq 36): stop here
            if found and min(f[0] for f in found) <= (k + 1) * self.gate1:
                break
        found.sort(key=lambda f: (f[1], f[0]))
        return [(f[3], f[4]) for f in found]

    def _ransac(self, A, r, s, kmax) -> list[tuple[np.ndarray, np.ndarray]]:
        """Seeded RANSAC over minimal 4-anchor sets; inliers by the one-range gate, refitted."""
        n = len(r)
        it = self.config.ransac_iterations
        masks = np.zeros((it, n), dtype=bool)
        for row in range(it):
            masks[row, self._rng.choice(n, size=4, replace=False)] = True
        _, _, res = fit_subsets(A, r, s, masks)
        inl = res * res <= self.gate1
        if self.config.nlos_only:  # a range too short for the geometry is no NLOS outlier
            inl = inl[~np.any(~inl & (res < 0.0), axis=1)]
        inl = inl[inl.sum(axis=1) >= n - kmax]
        if not len(inl):
            return []
        inl = np.unique(inl, axis=0)
        _, chi2, res = fit_subsets(A, r, s, inl)
        dof = inl.sum(axis=1) - 3
        ok = [i for i in range(len(inl)) if chi2[i] <= chi2_bound(int(dof[i]), self.level)]
        ok.sort(key=lambda i: (-int(inl[i].sum()), chi2[i]))
        return [(inl[i], res[i]) for i in ok]

    def _mirror_note(self, est: Estimate, anchor_ids, ranges, sigmas) -> None:
        """Mirror-ambiguous fix: which twin the TLS cost (eq 36) prefers, and by how much."""
        if "mirror ambiguity" not in (est.reason or "") or est.position is None:
            return
        data = self._clean(anchor_ids, ranges, sigmas)
        if data is None:
            return
        _, A, r, s = data
        twin0 = mirror_through_plane(A, np.asarray(est.position, float).reshape(3))
        # polished from the mirrored start only (a trilateration start would return the fix)
        w = np.ascontiguousarray(1.0 / (s * s))
        A, r = np.ascontiguousarray(A, dtype=float), np.ascontiguousarray(r, dtype=float)
        twin = levenberg_marquardt(
            A, r, w, np.ascontiguousarray(twin0, dtype=float).reshape(3), 20
        )[0]
        c_fix = tls_cost(A, r, s, est.position, self.gate1)
        c_twin = tls_cost(A, r, s, twin, self.gate1)
        which = "the published fix" if c_fix <= c_twin else "the mirror twin"
        _note(
            est,
            f"robust cost (TLS, cbar^2 {self.gate1:.3g}) prefers {which} by "
            f"{abs(c_twin - c_fix):.3g} (fix {c_fix:.3g}, twin {c_twin:.3g} at "
            f"{np.round(twin, 3).tolist()})",
        )


@functools.lru_cache(maxsize=64)
def _swap_masks(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(pairs (M, 2), masks (M, n * n)) over the n x n virtual measurements (anchor k, range l)
    at column k n + l: for each pair (i, j), range k at anchor k for k not in {i, j}, range j at
    anchor i and range i at anchor j."""
    pairs = np.array(list(itertools.combinations(range(n), 2)), dtype=np.intp).reshape(-1, 2)
    masks = np.zeros((len(pairs), n * n), dtype=bool)
    diag = np.arange(n) * (n + 1)
    for m, (i, j) in enumerate(pairs):
        masks[m, diag] = True
        masks[m, [i * (n + 1), j * (n + 1)]] = False
        masks[m, [i * n + j, j * n + i]] = True
    pairs.setflags(write=False)
    masks.setflags(write=False)
    return pairs, masks


def swap_alternative(
    anchors,
    ranges,
    sigmas,
    position,
    covariance,
    level: float,
    far_m: float,
    max_chi2: float = math.inf,
) -> tuple[int, int, np.ndarray] | None:
    """(i, j, position) of the window explained with the ranges of anchors i and j exchanged (a
    map with two ids swapped): the weighted eq 26 fit of every range with r_i and r_j swapped
    passes the chi-square test at ``level`` (N - 3 dof), is at most ``max_chi2`` (about as
    good as the fix: the caller passes the fix's eq 36 cost + cbar^2) and lies more than
    ``far_m`` from
    ``position`` or outside its ``chi2(3)`` ellipse at ``level`` (``covariance``); the lowest
    chi-square of those, or None. All C(N, 2) fits in one compiled batched call
    (``kernels.range_consensus.fit_masks`` over the N^2 virtual measurements of
    :func:`_swap_masks`), started at each fit's trilateration and at ``position``."""
    A = np.asarray(anchors, float).reshape(-1, 3)
    r = np.asarray(ranges, float).reshape(-1)
    s = np.asarray(sigmas, float).reshape(-1)
    n = len(r)
    x = np.asarray(position, float).reshape(3)
    if n < 5 or not np.all(np.isfinite(x)):
        return None
    pairs, masks = _swap_masks(n)
    Av = np.ascontiguousarray(np.repeat(A, n, axis=0))
    rv = np.ascontiguousarray(np.tile(r, n))
    sv = np.ascontiguousarray(np.tile(s, n))
    X, chi2, _ = _fit_masks(Av, rv, sv, masks, np.ascontiguousarray(x), True, 8)
    distinct = trust.distinct_fixes(X, x, covariance, far_m, level)
    good = (chi2 <= chi2_bound(n - 3, level)) & (chi2 <= max_chi2)
    ok = distinct & good & np.all(np.isfinite(X), axis=1)
    hit = np.flatnonzero(ok)
    if not len(hit):
        return None
    best = int(hit[np.argmin(chi2[hit])])
    return int(pairs[best, 0]), int(pairs[best, 1]), X[best]


def variance_factor(est: Estimate) -> float:
    """A posteriori variance factor on the inlier set: the covariance times
    max(1, chi2 / dof) when the chi-square of the (inlier) fix exceeds its dof (the range sigmas
    were too small for this window; never shrunk). Returns the factor applied."""
    if est.covariance is None or not est.chi2_dof > 0 or not math.isfinite(est.chi2):
        return 1.0
    f = max(1.0, float(est.chi2) / float(est.chi2_dof))
    est.covariance = np.asarray(est.covariance, float) * f
    return f


def ellipse_semi_axis(covariance) -> float:
    """Largest semi-axis [m] of the 99 % ellipse of a 3x3 position covariance (inf: none)."""
    if covariance is None:
        return math.inf
    c = np.asarray(covariance, float)[:3, :3]
    if not np.all(np.isfinite(c)):
        return math.inf
    lam = float(np.max(np.linalg.eigvalsh(0.5 * (c + c.T))))
    return math.sqrt(CHI2_3_99 * lam) if lam >= 0 else math.inf


def offset_free_semi_axis(anchors, sigmas, position, z_sigma: float = 0.0) -> float:
    """Largest semi-axis [m] of the 99 % ellipse of a range fix whose ranges share one unknown
    offset b (``r_k = |x - a_k| + b + e_k``: an uncalibrated antenna delay, the usual UWB bias):
    the position block of the inverse Gauss-Newton information of (x, b) (paper 000 eq 26 with
    b a nuisance); inf when (x, b) is not determined. ``z_sigma`` > 0: a declared tag height
    of that std adds 1 / z_sigma^2 to the z information, and 4 ranges suffice (else 5)."""
    A = np.asarray(anchors, float).reshape(-1, 3)
    x = np.asarray(position, float).reshape(1, 3)
    d = np.linalg.norm(x - A, axis=1, keepdims=True)
    if len(A) < (4 if z_sigma > 0.0 else 5) or not np.all(d > 0):
        return math.inf
    J = np.hstack([(x - A) / d, np.ones((len(A), 1))])
    w = 1.0 / np.asarray(sigmas, float).reshape(-1) ** 2
    info = (J * w[:, None]).T @ J
    if z_sigma > 0.0:
        info[2, 2] += 1.0 / z_sigma**2
    try:
        cov = np.linalg.inv(info)
    except np.linalg.LinAlgError:
        return math.inf
    return ellipse_semi_axis(cov)


def add_position_floor(est: Estimate, sigma_m: float) -> None:
    """Covariance + sigma_m^2 I: a position-level error (anchor survey, antenna phase centres,
    map frame) that shifts the fix without showing in any range residual, so neither the chi-square
    nor the variance factor can see it (calibration/range_position_floor.py measures it)."""
    if est.covariance is not None and sigma_m > 0.0:
        est.covariance = np.asarray(est.covariance, float) + sigma_m * sigma_m * np.eye(3)


def leave_one_out_shift(
    anchors, ranges, sigmas, position, nlos_only: bool = False
) -> tuple[float, int]:
    """(largest |x_-k - x| [m], k): how far the fix moves when one range is left out, over the
    ranges (>= 5; else (0, -1)); each x_-k is the weighted eq 26 fit of the other ranges from x
    (compiled Levenberg-Marquardt). A range with bias b moves the fix by about its
    sensitivity times b (Baarda's external reliability); leaving it out undoes that shift.
    ``nlos_only``: only ranges longer than the others' fit predicts (r_k > |x_-k - a_k|)."""
    A = np.asarray(anchors, float).reshape(-1, 3)
    n = len(A)
    if n < 5:
        return 0.0, -1
    x = np.asarray(position, float).reshape(3)
    r = np.asarray(ranges, float).reshape(-1)
    X, _, _ = fit_subsets(A, r, np.asarray(sigmas, float), leave_k_out(n, 1), x)
    d = np.linalg.norm(X - x[None], axis=1)  # row k of leave_k_out(n, 1) leaves out range k
    if not np.all(np.isfinite(d)):
        return math.inf, -1
    if nlos_only:
        d = np.where(r > np.linalg.norm(A - X, axis=1), d, 0.0)
    k = int(np.argmax(d))
    return (float(d[k]), k) if d[k] > 0.0 else (0.0, -1)
