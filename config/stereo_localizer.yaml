# Parameters of the stereo_localizer node (ros2 run autotight_ros stereo_localizer
#   --ros-args --params-file <share>/autotight_ros/config/stereo_localizer.yaml).
# Topics (remap with --ros-args -r): keypoints (in), landmarks (in, unless map_file), pose, certificate,
# odometry, path, map_markers (out). Thresholds marked dynamic in `--help` may be set at run time.
/**:  # any node name and namespace (a launch file may rename or namespace the node)
  ros__parameters:
    map_file: ""                 # YAML map (landmarks: [{id, xyz}]); empty: subscribe map_topic
    map_topic: landmarks         # PointCloud2 id, x, y, z; transient local
    map_frame: map
    # Intrinsics (starrynight dataset3.mat); ignored when both camera_info_*_topic are set.
    fu: 484.5
    fv: 484.5
    cu: 321.68
    cv: 247.48
    baseline: 0.24
    pixel_sigma_u: 1.0           # px
    pixel_sigma_v: 1.0           # px
    pixel_correlation: 0.0       # left/right pixel noise correlation (autotight-calibrate)
    camera_info_left_topic: ""
    camera_info_right_topic: ""
    camera_info_latched: false
    strategy: local_certify      # local_certify | sdp
    constraints: templates       # templates | analytic | primary
    templates_path: ""           # empty: <share>/autotight_ros/config/templates
    svr_min: 1.0e+6              # paper 001: eigenvalue ratio >= 1e6
    rdg_max: 1.0e-5              # per-pose gap; paper 000 judges tightness at 0.1 %
    eps_max: 1.0e-3              # paper 000 VII-C certificate residual
    min_measurements: 3
    consistency_level: 0.999     # chi2 quantile of the consistency test (OK only when trusted)
    conf_radius_max_pos_m: 0.0   # trusted only with the confidence radius below (docs/trust.md; 0: no limit)
    conf_radius_max_rot_deg: 0.0
    rectification_max_sigma: 4.0  # stereo: refuse |v_l - v_r| > 4 sigma
    min_trusted_measurements: 4  # stereo: fewer landmarks are never trusted
    max_position_error_m: 0.5    # stereo: 5 sigma (error_bound_sigmas) must fit within it (docs/trust.md; 0: no limit)
    error_bound_sigmas: 5.0
    calib_sigma_focal_px: 0.0    # stereo: declared calibration uncertainty (1 sigma; 0: exact)
    calib_sigma_principal_px: 0.0
    calib_sigma_baseline_m: 0.0
    range_subset_check: false    # range: refuse a fix when another anchor subset explains the window (docs/trust.md)
    max_solve_ms: 0.0            # 0: no limit
    qos_depth: 5
    ransac: false                # RANSAC inlier selection before the certified solve
    ransac_method: points3       # points3 (3-point + chi2 gate) | epnp (OpenCV)
    ransac_reprojection_px: 3.0  # px, left image
    process_period_s: 0.001      # s, solve delay of keypoints parked during a solve
    max_keypoints: 5000          # larger keypoint clouds are rejected with a reason
    stamp_reset_s: 10.0          # s; a stamp this far before the newest restarts the ordering
    max_stamp_ahead_s: 60.0      # s; a stamp this far after the node clock is rejected alone
    max_stamp_jump_s: 1.0        # s; a larger forward jump sets the ordering only once the next input confirms it
    executor: waitset    # waitset | single_threaded | events (unbounded backlog); ros2 run only
    # Frames (REP-103/105): the pose published is base_frame's (camera_frame's when empty).
    camera_frame: camera_left_optical
    base_frame: ""
    base_T_camera: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]  # camera in base: x y z qx qy qz qw
    odom_frame: ""               # set: tf map -> odom (composed with odom -> base) instead of map -> base
    odom_topic: odom             # odom -> base from nav_msgs/Odometry where tf2 is unavailable
    publish_tf: true
    path_length: 1000            # certified poses kept in the path output
    visualization_period_s: 0.5  # s, path and map_markers at most this often (0: every pose)
    # Robot outputs follow `trusted`: pose, odometry, tf and path carry trusted estimates only.
    publish_estimate: false      # true: every estimate, own covariance, on `estimate`
    publish_untrusted: false     # true: untrusted ones on pose/odometry too (never tf/path)
    untrusted_covariance_scale: 100.0  # covariance factor of those untrusted ones
