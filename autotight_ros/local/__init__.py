"""autotight_ros local package."""
