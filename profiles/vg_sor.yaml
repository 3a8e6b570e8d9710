description: >-
  The thesis' final chain: depth crop 0.5–1.85 m, PCL VoxelGrid 1 cm, StatisticalOutlierRemoval meanK 25 / 1.0 σ,
  nearest point, 1 cm deadband.
perception:
  backend: exact
  crop: {enabled: true, min_depth_m: 0.5, max_depth_m: 1.85}
  voxel: {enabled: true, leaf_m: 0.01}
  sor: {enabled: true, k: 25, std_mul: 1.0}
  nearest: {method: raw}
mapping:
  deadband_m: 0.01
planner:
  type: timeparam
