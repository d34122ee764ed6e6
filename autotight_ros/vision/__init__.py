"""Image front ends (no ROS): AprilTag detection on rectified stereo pairs, synthetic renders."""
