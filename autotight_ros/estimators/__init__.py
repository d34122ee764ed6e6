"""Estimators: measurements -> (pose, certificate); no ROS imports."""
from autotight_ros.estimators.config import EstimatorConfig
from autotight_ros.estimators.constraints import (AnalyticWahbaConstraints, ConstraintProvider,
                                                  PrimaryOnly, make_provider, register_provider)
from autotight_ros.estimators.range import RangeLocalizer
from autotight_ros.estimators.range_only import RangeOnlyEstimator
from autotight_ros.estimators.stereo import StereoLocalizer
from autotight_ros.estimators.wahba import WahbaEstimator

__all__ = [
    "EstimatorConfig", "AnalyticWahbaConstraints", "ConstraintProvider", "PrimaryOnly",
    "make_provider", "register_provider", "RangeLocalizer", "RangeOnlyEstimator",
    "StereoLocalizer", "WahbaEstimator",
]
