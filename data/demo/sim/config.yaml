# Calibration config written by `fgcalib simulate scenario.yaml` (seed 2025); truth in truth.yaml.
# Run: fgcalib run config.yaml
robot: {urdf: nominal.urdf, base_frame: robot_base_link}
bags:
- {path: scenes/scene_000.bag, group: A, scene_gap: 1.0}
- {path: scenes/scene_001.bag, group: B, scene_gap: 1.0}
- {path: scenes/scene_002.bag, group: C, scene_gap: 1.0}
- {path: scenes/scene_003.bag, group: D, scene_gap: 1.0}
- {path: scenes/scene_004.bag, group: A, scene_gap: 1.0}
- {path: scenes/scene_005.bag, group: B, scene_gap: 1.0}
- {path: scenes/scene_006.bag, group: C, scene_gap: 1.0}
- {path: scenes/scene_007.bag, group: D, scene_gap: 1.0}
- {path: scenes/scene_008.bag, group: A, scene_gap: 1.0}
- {path: scenes/scene_009.bag, group: B, scene_gap: 1.0}
- {path: scenes/scene_010.bag, group: C, scene_gap: 1.0}
kinematics: {source: joint_states, topic: /joint_states}
cameras:
- {name: chest, frame: chest_camera_link, topic: /yolo_chest_detection}
- {name: arm, frame: arm_camera_link, topic: /yolo_arm_detection}
association: {labels: strict}
objects:
  surface_offset: estimate
  classes:
    apple: {radius: 0.035}
    orange: {radius: 0.04}
parameters:
- joint: chest_camera_joint
  offset: origin
  free: [x, y, z]
- joints: [joint1, joint2, joint3, joint4, joint5, joint6]
  offset: angle
- joint: arm_camera_joint
  offset: origin
  free: [x, y, z, roll, pitch, yaw]
noise: {model: stereo, sigma_lateral: 0.003, range_a: 0.002, range_b: 0.004, view_sigma: 0.002}
solver: {method: levenberg_marquardt, robust: huber, max_iterations: 100}
output: {dir: out}
