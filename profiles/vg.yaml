description: Depth crop + PCL VoxelGrid 1 cm, then the nearest point (no outlier removal).
perception:
  backend: exact
  crop: {enabled: true, min_depth_m: 0.5, max_depth_m: 1.85}
  voxel: {enabled: true, leaf_m: 0.01}
  nearest: {method: raw}
mapping:
  deadband_m: 0.01
planner:
  type: timeparam
