description: >-
  The thesis' first chain: depth crop, PCL VoxelGrid 1 cm, RadiusOutlierRemoval r 0.5 m / 80 neighbours,
  StatisticalOutlierRemoval meanK 25 / 1.0 σ, nearest point, 1 cm deadband.
perception:
  backend: exact
  crop: {enabled: true, min_depth_m: 0.5, max_depth_m: 1.85}
  voxel: {enabled: true, leaf_m: 0.01}
  ror: {enabled: true, radius_m: 0.5, min_neighbors: 80}
  sor: {enabled: true, k: 25, std_mul: 1.0}
  nearest: {method: raw}
mapping:
  deadband_m: 0.01
planner:
  type: cartesian
  eef_step_m: 0.01
  jump_threshold: 1.7
