"""autotight_ros sdp package."""
