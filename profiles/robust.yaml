description: >-
  Our default: the fast organized backend with the robust nearest point (supported surface, refined) on the whole
  frame, speed-adaptive smoothing whose prediction fades in with speed (still at rest, no lag in motion), and online
  jerk-limited servo tracking (ruckig) every control cycle.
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
  tracking: {enabled: true, switch_margin_m: 0.015, switch_frames: 3, gate_radius_m: 0.04, separation_m: 0.02, lost_s: 0.1,
             window_m: 0.05, max_candidates: 8}
mapping:
  deadband_m: 0.0
  # speed-adaptive predictor (python -m bench smoothing): a One Euro low-pass (0.5 Hz at rest, + 100 Hz per m/s
  # of the target's speed) predicting the arm's delay + 45 ms ahead (the servo's tracking lag), with a gain that
  # fades in between 0.02 and 0.05 m/s, above the 4–13 mm/s a still Kinect v2 target's noise shows: noise at rest
  # is filtered, never extrapolated
  smoothing: {type: adaptive, min_cutoff_hz: 0.5, beta: 100.0, d_cutoff_hz: 1.0, d_beta: 20.0,
              predict_min_speed_m_s: 0.02, predict_full_speed_m_s: 0.05, predict_s: 0.045}
planner:
  type: servo
  max_jerk_rad_s3: 2000.0
  # no goal extrapolation: the smoother predicts already; carrying its goals on at their frame-to-frame velocity
  # (0.05 s, with predict_s 0.015) moved the arm at rest 1.6× as much (2.8 → 4.4 mm/s of path) and lagged more
  goal_extrapolation_s: 0.0
