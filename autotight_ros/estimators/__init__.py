"""autotight_ros estimators package."""
