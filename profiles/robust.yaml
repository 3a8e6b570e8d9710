description: >-
  Our default: the fast organized backend with the robust nearest point (supported surface, refined) on the whole
  frame, constant-velocity Kalman smoothing with prediction, and online jerk-limited servo tracking (ruckig) every control cycle.
perception:
  backend: fast
  crop: {enabled: true, min_depth_m: 0.5, max_depth_m: 1.85}
  nearest:
    method: robust
    support_radius_m: 0.015
    min_support: 5
    min_support_fraction: 0.1
    refine_radius_m: 0.016
    min_confidence: 0.0
    border_margin_px: 0
  # hysteresis between fingertips at nearly the same range: keep the followed tip unless another is nearer by
  # 15 mm for 3 frames in a row (100 ms at 30 Hz)
  tracking: {enabled: true, switch_margin_m: 0.015, switch_frames: 3, gate_radius_m: 0.04, separation_m: 0.02,
             window_m: 0.05, max_candidates: 8}
mapping:
  deadband_m: 0.0
  # constant-velocity Kalman; predicts 15 ms ahead to cancel the servo's tracking lag
  smoothing: {type: kalman, process_accel_m_s2: 2.0, measurement_noise_m: 0.002, predict_s: 0.015}
planner:
  type: servo
  max_jerk_rad_s3: 2000.0
  goal_extrapolation_s: 0.05
