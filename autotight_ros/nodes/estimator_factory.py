"""Node parameters -> EstimatorConfig -> estimator facades (the only place nodes meet estimators).

The estimator (constraint set, templates, SDP set-up) is built once, when the node starts, so a
bad ``constraints``/``templates_path`` refuses the start even when the map arrives later on a
topic; the facades built for each new map or camera reuse it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from autotight_ros.errors import AutotightError
from autotight_ros.estimators.config import EstimatorConfig, TightnessThresholds
from autotight_ros.estimators.range import RangeLocalizer
from autotight_ros.estimators.stereo import StereoLocalizer
from autotight_ros.paths import templates_dir as installed_templates_dir
from autotight_ros.types import PointMap, StereoCamera

EMPTY_MAP = PointMap(ids=np.zeros(0, dtype=np.int64), points=np.zeros((0, 3)))


class EstimatorSetupError(AutotightError, ValueError):
    """The estimator cannot be built from the parameters (message names the parameter)."""


def estimator_config(params: Mapping[str, Any]) -> EstimatorConfig:
    """EstimatorConfig of the node parameters declared in ``localizer_base.common_params``."""
    try:
        thresholds = TightnessThresholds(
            svr_min=params["svr_min"], rdg_max=params["rdg_max"], eps_max=params["eps_max"]
        )
    except ValueError as err:
        raise EstimatorSetupError(f"tightness parameters svr_min/rdg_max/eps_max: {err}") from err
    templates = params["templates_path"] or str(installed_templates_dir())
    try:
        return EstimatorConfig(
            strategy=params["strategy"],
            thresholds=thresholds,
            constraints=params["constraints"],
            templates_dir=templates,
            max_solve_ms=params["max_solve_ms"] or None,
            min_measurements=params["min_measurements"],
            ransac=bool(params.get("ransac", EstimatorConfig.ransac)),
            ransac_reprojection_px=float(
                params.get("ransac_reprojection_px", EstimatorConfig.ransac_reprojection_px)
            ),
            ransac_method=str(params.get("ransac_method", EstimatorConfig.ransac_method)),
            consistency_level=float(
                params.get("consistency_level", EstimatorConfig.consistency_level)
            ),
            **{
                k: float(params.get(k, 0.0)) or float("inf")  # 0: no limit
                for k in ("conf_radius_max_pos_m", "conf_radius_max_rot_deg")
            },
            rectification_max_sigma=float(
                params.get("rectification_max_sigma", EstimatorConfig.rectification_max_sigma)
            ),
            min_trusted_measurements=int(
                params.get("min_trusted_measurements", EstimatorConfig.min_trusted_measurements)
            ),
            max_position_error_m=float(  # 0: no limit; absent: the default gate
                params.get("max_position_error_m", EstimatorConfig.max_position_error_m)
            )
            or float("inf"),
            error_bound_sigmas=float(
                params.get("error_bound_sigmas", EstimatorConfig.error_bound_sigmas)
            ),
            range_subset_check=bool(
                params.get("range_subset_check", EstimatorConfig.range_subset_check)
            ),
            **{
                k: float(params.get(k, 0.0))
                for k in (
                    "calib_sigma_focal_px",
                    "calib_sigma_principal_px",
                    "calib_sigma_baseline_m",
                )
            },
        )
    except ValueError as err:
        raise EstimatorSetupError(f"estimator parameters: {err}") from err


def make_stereo_localizer(
    params: Mapping[str, Any], camera: StereoCamera, landmarks: PointMap = EMPTY_MAP, estimator=None
) -> StereoLocalizer:
    """StereoLocalizer facade; ``estimator`` (from an earlier facade) skips the set-up."""
    config = estimator_config(params)
    return _build(params, lambda: StereoLocalizer(camera, landmarks, config, estimator=estimator))


def make_range_localizer(
    params: Mapping[str, Any], anchors: PointMap = EMPTY_MAP, estimator=None
) -> RangeLocalizer:
    """RangeLocalizer facade; ``estimator`` (from an earlier facade) skips the set-up."""
    config = estimator_config(params)
    return _build(params, lambda: RangeLocalizer(anchors, config, estimator=estimator))


def _build(params: Mapping[str, Any], build):
    try:
        return build()
    except (ValueError, OSError) as err:
        raise EstimatorSetupError(_setup_message(params, err)) from err


def _setup_message(params: Mapping[str, Any], err: Exception) -> str:
    if params["constraints"] == "templates":
        where: str | None = params["templates_path"] or str(installed_templates_dir())
        return f"parameters 'constraints'/'templates_path' (templates from {where}): {err}"
    return f"estimator set-up failed: {err}"
