description: Nearest valid point of the whole frame, no filter at all (the baseline every filter must beat).
perception:
  backend: exact
  crop: {enabled: false}
  nearest: {method: raw}
mapping:
  deadband_m: 0.01
planner:
  type: direct
