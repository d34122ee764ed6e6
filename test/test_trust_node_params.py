"""The trust settings of ``EstimatorConfig`` reach the estimators through the node parameters."""

from __future__ import annotations

import math

import pytest

from autotight_ros.estimators.config import EstimatorConfig
from autotight_ros.nodes.estimator_factory import EstimatorSetupError, estimator_config
from autotight_ros.nodes.localizer_base import common_params

NEW = (
    "max_position_error_m",
    "error_bound_sigmas",
    "calib_sigma_focal_px",
    "calib_sigma_principal_px",
    "calib_sigma_baseline_m",
    "range_subset_check",
)


def _defaults() -> dict:
    return {p.name: p.default for p in common_params("/map", 3, 5)}


def test_node_defaults_give_the_estimator_defaults():
    cfg, ref = estimator_config(_defaults()), EstimatorConfig()
    for name in NEW:
        assert getattr(cfg, name) == getattr(ref, name), name


def test_node_parameters_set_the_trust_settings():
    params = _defaults() | {
        "max_position_error_m": 0.5,
        "error_bound_sigmas": 3.0,
        "calib_sigma_focal_px": 2.0,
        "calib_sigma_principal_px": 1.5,
        "calib_sigma_baseline_m": 0.001,
        "range_subset_check": True,
    }
    cfg = estimator_config(params)
    assert cfg.max_position_error_m == 0.5 and cfg.error_bound_sigmas == 3.0
    assert (cfg.calib_sigma_focal_px, cfg.calib_sigma_principal_px) == (2.0, 1.5)
    assert cfg.calib_sigma_baseline_m == 0.001 and cfg.range_subset_check is True
    assert math.isinf(estimator_config(params | {"max_position_error_m": 0.0}).max_position_error_m)


def test_a_negative_calibration_sigma_refuses_the_start():
    with pytest.raises(EstimatorSetupError, match="calib_sigma_focal_px"):
        estimator_config(_defaults() | {"calib_sigma_focal_px": -1.0})
