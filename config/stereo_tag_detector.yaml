# Parameters of the stereo_tag_detector node (ros2 run autotight_ros stereo_tag_detector
#   --ros-args --params-file <share>/autotight_ros/config/stereo_tag_detector.yaml).
# Topics: left/image_rect, right/image_rect, left/camera_info, right/camera_info (in), keypoints (out).
/**:
  ros__parameters:
    family: 36h11                # AprilTag family: 16h5 | 25h9 | 36h10 | 36h11
    corners: false               # true: 4 keypoints per tag, ids 4*tag+k (map must use the same ids)
    max_row_diff_px: 2.0         # px, left/right row difference allowed in the rectified pair
    roi_tracking: true           # search near last frame's tags; false: both images whole each pair
    full_frame_period: 10        # with roi_tracking: whole left image every N pairs (new tags)
    roi_margin_px: 40.0          # px, margin around a tag's last box (at least half its side)
    decimate: 1                  # >1: find tags on the shrunk image (misses tags < ~decimate*30 px)
    threshold_window_px: 13      # px, odd adaptive threshold window; 0: OpenCV's sweep 3, 13, 23
    small_tag_px: 32.0           # px, whole images and boxes with a tag below this add a 3 px window
    pair_buffer: 5               # unpaired images kept per side
    qos_depth: 5
