"""autotight_ros nodes package."""
