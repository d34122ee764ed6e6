"""autotight_ros problems package."""
