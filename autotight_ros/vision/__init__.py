"""Image front ends (no ROS): AprilTag detection on rectified stereo pairs (renders: sim/tag_images)."""
