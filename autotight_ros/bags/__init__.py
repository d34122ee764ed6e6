"""autotight_ros bags package."""
