"""autotight_ros geometry package."""
