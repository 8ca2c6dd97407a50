# Every parameter of invariant_recognition's nodes at its default, one section per node name
# (the names the executables and the pipeline give their nodes).  Copy this file, change what
# your robot needs, and pass it as the launch files' params_file:=... or with
# --ros-args --params-file.  The README's node tables say what each parameter means.
conic_detector:
  ros__parameters:
    slop: 0.05
    queue_size: 5
    image_transport: raw
    max_image_pixels: 16777216
    min_side: 16
    invariant_fits: true
    merge_duplicates: true
    curvature_correction: true
    optics_blur_sigma: 0.0
    min_arc_coverage_deg: 120.0
    group_arcs: true
    time_jump_tolerance: 0.0
    autostart: true
    diagnostics_period: 1.0
    reason_log_period: 5.0
    trim_heap: true
invariant_descriptor:
  ros__parameters:
    use_invariant_fits: false
    max_conics: 90
    pair_reach: 3.5
    queue_size: 5
    max_cloud_bytes: 67108864
    autostart: true
    diagnostics_period: 1.0
    reason_log_period: 5.0
    trim_heap: true
model_base:
  ros__parameters:
    database: models.sqlite
    allow_writes: false
    autostart: true
    diagnostics_period: 1.0
    reason_log_period: 5.0
    trim_heap: true
recognizer:
  ros__parameters:
    slop: 0.05
    queue_size: 5
    join_size: 30
    verify_with_edges: true
    lookup_timeout: 1.0
    max_hits: 16
    max_distance: 3.0
    min_score: 0.75
    query_sigma_scale: 3.0
    model_tolerance_floor: 0.7
    projective_min_score: 0.5
    supported_fraction: 0.5
    alternative_margin: 0.05
    pairs_per_hypothesis: 2
    max_hypotheses: 32
    screen_max_samples: 32
    max_pose_solves: 16
    max_failed_poses: 3
    refine_pose: true
    min_range: 0.0
    max_range: 0.0
    marker_lifetime: 0.5
    max_cloud_bytes: 67108864
    time_jump_tolerance: 0.0
    image_transport: raw
    autostart: true
    diagnostics_period: 1.0
    reason_log_period: 5.0
    trim_heap: true

shape_acquisition:
  ros__parameters:
    input: image
    image_transport: raw
    warmup_frames: 10
    min_seen: 0.9
    basis: ''
    noise_px: 1.0
    max_features: 100
    quality: 0.05
    model_base_service: /model_base/add_model
    store_timeout: 5.0
    queue_size: 5
    autostart: true
    diagnostics_period: 1.0
    reason_log_period: 5.0
    trim_heap: true
point_recognizer:
  ros__parameters:
    input: features
    image_transport: raw
    max_points: 12
    min_points: 3
    noise_px: 1.0
    max_f_B: 0.3
    max_f_b: 0.3
    tolerance: 0.03
    quality: 0.05
    model_base_service: /model_base/point_sets
    refresh_period: 5.0
    queue_size: 2
    autostart: true
    diagnostics_period: 1.0
    reason_log_period: 5.0
    trim_heap: true
