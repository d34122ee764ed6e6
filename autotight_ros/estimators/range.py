"""Range facade: anchor ids + ranges + anchor map -> certified position.

Unknown anchors, non-finite and non-positive ranges and duplicate anchors are dropped with counted
reasons; fewer than ``min_measurements`` (default 4) remaining gives ``invalid_input``.
"""

from __future__ import annotations

import numpy as np

from autotight_ros.estimators.config import EstimatorConfig
from autotight_ros.estimators.consistency import check_range
from autotight_ros.estimators.range_only import RangeOnlyEstimator
from autotight_ros.estimators.trust import gap_rel_cost
from autotight_ros.types import Estimate, PointMap, RangeMeasurements, Status


def first_of_each(ids: np.ndarray) -> np.ndarray:
    """Mask of the first occurrence of each id (a later duplicate anchor is dropped)."""
    _, first = np.unique(ids, return_index=True)
    mask = np.zeros(len(ids), dtype=bool)
    mask[first] = True
    return mask


class RangeLocalizer:
    def __init__(
        self,
        anchor_map: PointMap,
        config: EstimatorConfig | None = None,
        estimator: RangeOnlyEstimator | None = None,
    ):
        self.map = anchor_map
        self.config = config or EstimatorConfig(constraints="primary")
        self.estimator = estimator or RangeOnlyEstimator(self.config)

    def check(self, est: Estimate, meas: RangeMeasurements) -> None:
        """The consistency test of a fix (``consistency.check_range``)."""
        check_range(est, meas, self.config.consistency_level)

    def localize(self, anchor_ids, ranges, stamp: float | None = None, sigmas=None) -> Estimate:
        try:
            ids = np.asarray(anchor_ids).reshape(-1).astype(np.int64)
            r = np.asarray(ranges, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            return Estimate(
                status=Status.INVALID_INPUT,
                stamp=stamp,
                reason=f"anchor ids must be integers and ranges numbers: {exc}",
            )
        if len(ids) != len(r):
            return Estimate(
                status=Status.INVALID_INPUT,
                stamp=stamp,
                reason=f"{len(ids)} anchor ids but {len(r)} ranges",
            )
        anchors, known = self.map.lookup(ids)
        keep = known.copy()
        bad = keep & ~np.isfinite(r)
        keep &= ~bad
        nonpos = keep & ~(r > 0)
        keep &= ~nonpos
        dup = keep & ~first_of_each(ids)
        keep &= ~dup
        counts = {
            "unknown anchor": int(np.count_nonzero(~known)),
            "non-finite range": int(np.count_nonzero(bad)),
            "non-positive range": int(np.count_nonzero(nonpos)),
            "duplicate anchor": int(np.count_nonzero(dup)),
        }
        drops = {k: v for k, v in counts.items() if v}
        summary = ", ".join(f"{n} x {k}" for k, n in sorted(drops.items()))
        n_rej = int(sum(drops.values()))
        if keep.sum() < self.estimator.min_measurements:
            why = (
                f"{int(keep.sum())} usable ranges, need at least {self.estimator.min_measurements}"
            )
            return Estimate(
                status=Status.INVALID_INPUT,
                stamp=stamp,
                n_measurements=int(keep.sum()),
                n_rejected=n_rej,
                reason=why + (f" (dropped: {summary})" if drops else ""),
            )
        sig = None if sigmas is None else np.asarray(sigmas, dtype=float).reshape(-1)[keep]
        meas = RangeMeasurements(anchors=anchors[keep], ranges=r[keep], sigmas=sig, ids=ids[keep])
        est = self.estimator.estimate(meas, stamp=stamp)
        self.check(est, meas)
        est.gap_rel_cost = gap_rel_cost(est.cost, est.dual_cost)
        est.n_rejected = n_rej
        if drops:
            est.reason = (
                f"{est.reason}; dropped: {summary}" if est.reason else f"dropped: {summary}"
            )
        return est
