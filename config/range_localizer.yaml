# Parameters of the range_localizer node (ros2 run autotight_ros range_localizer
#   --ros-args --params-file <share>/autotight_ros/config/range_localizer.yaml).
# Topics (remap with --ros-args -r): ranges (in), anchors (in, unless map_file), pose, certificate,
# odometry, path, map_markers (out). Thresholds marked dynamic in `--help` may be set at run time.
/**:  # any node name and namespace (a launch file may rename or namespace the node)
  ros__parameters:
    map_file: ""                 # YAML map (anchors: [{id, xyz}]); empty: subscribe map_topic
    map_topic: anchors           # PointCloud2 id, x, y, z; transient local
    map_frame: map
    range_sigma: 0.1             # m, used when sensor_msgs/Range.variance is 0
    window_s: 0.1                # s of stamp time per position
    close_on_all_anchors: true   # close the window once every anchor reported
    strategy: local_certify      # local_certify | sdp
    constraints: templates       # templates | analytic | primary
    templates_path: ""
    svr_min: 1.0e+6
    rdg_max: 1.0e-5
    eps_max: 1.0e-3
    min_measurements: 4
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
    max_solve_ms: 0.0
    qos_depth: 50
    max_window_ranges: 64        # a window also closes when it holds this many ranges
    stamp_reset_s: 10.0          # s; a stamp this far before the newest restarts the ordering
    max_stamp_ahead_s: 60.0      # s; a stamp this far after the node clock is rejected alone
    max_stamp_jump_s: 1.0        # s; a larger forward jump sets the ordering only once the next input confirms it
    executor: waitset    # waitset | single_threaded | events (unbounded backlog); ros2 run only
    anchor_id_pattern: ""        # regex, group 1 = anchor id in Range.header.frame_id
    calibration_file: ""         # per-anchor bias/sigma YAML (autotight-calibrate --node range)
    robust: true                 # NLOS-robust consensus over anchors (docs/range-robust.md)
    max_outlier_fraction: 0.4    # robust: at most this fraction of a window's ranges rejected
    max_error_m: 1.0             # trusted only if the 99 % ellipse is within this [m] (no calibration_file: common range offset unknown)
    influence_gate: auto         # auto | always | never: max_error_m also bounds semi-axis + leave-one-out shift of an NLOS-like range (auto: always with calibration_file)
    subset_check: rejected       # rejected | always | never: a trusted fix that rejected ranges is tested against every other subset within cbar^2 of its cost (swapped / moved anchors)
    swap_check: false            # test a trusted fix against the window with two anchors' ranges exchanged (refuses fixes on symmetric anchor layouts)
    tag_height_m: 0.0            # declared tag height [m, map frame], used when tag_height_sigma_m > 0 (d = 2 certified fix)
    tag_height_sigma_m: 0.0      # its std [m]; 0: none declared (calibration_file's tag_height_m/_sigma_m apply, if any)
    # Frames (REP-103/105): the position published is tag_frame's (base_frame when set).
    tag_frame: uwb_tag
    base_frame: ""
    odom_frame: ""
    odom_topic: odom
    publish_tf: true
    path_length: 1000
    visualization_period_s: 0.5
    # Robot outputs follow `trusted`: pose, odometry, tf and path carry trusted estimates only.
    publish_estimate: false      # true: every estimate, own covariance, on `estimate`
    publish_untrusted: false     # true: untrusted ones on pose/odometry too (never tf/path)
    untrusted_covariance_scale: 100.0  # covariance factor of those untrusted ones
