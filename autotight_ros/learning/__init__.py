"""autotight_ros learning package."""
