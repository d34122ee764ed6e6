"""The declared tag height of a calibration run with ground truth (``tag_height_m`` and
``tag_height_sigma_m`` of the range calibration file; ``estimators/range_height.py``)."""

from __future__ import annotations

import numpy as np

#: the declared std is never below this [m] (mocap noise, the tag's sway on a moving robot)
MIN_TAG_HEIGHT_SIGMA_M = 0.05
MIN_SAMPLES = 10


def declared_tag_height(gt_z) -> tuple[float, float]:
    """(median, max(std, MIN_TAG_HEIGHT_SIGMA_M)) of the ground-truth tag heights [m]; a
    ValueError with fewer than MIN_SAMPLES finite heights."""
    z = np.asarray(gt_z, dtype=float).reshape(-1)
    z = z[np.isfinite(z)]
    if len(z) < MIN_SAMPLES:
        raise ValueError(f"{len(z)} ground-truth tag heights, need {MIN_SAMPLES}")
    return float(np.median(z)), max(float(np.std(z)), MIN_TAG_HEIGHT_SIGMA_M)
