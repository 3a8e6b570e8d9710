description: >-
  Our default: the fast organized backend with the robust nearest point (supported surface, refined) on the whole
  frame, light smoothing, and online servo tracking.
perception:
  backend: fast
  crop: {enabled: true, min_depth_m: 0.5, max_depth_m: 1.85}
  nearest: {method: robust}
mapping:
  deadband_m: 0.0
planner:
  type: direct
