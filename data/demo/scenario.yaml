# The thesis's setup, simulated: the OM-P with a chest camera (ZED 2) on a stand and an arm camera
# (ZED mini) on the wrist, looking at apples and oranges on a table in front of the robot.
# Generate the demo dataset with:  fgcalib simulate data/demo/scenario.yaml --out data/demo/sim
# (paths in this file are relative to it; angles in rad, lengths in m, times in s)
robot:
  urdf: robot.urdf
  base_frame: robot_base_link

cameras:
  - {name: chest, frame: chest_camera_link, topic: /yolo_chest_detection,
     fov: [1.9, 1.1], range: [0.3, 2.5], rate: 15, forward: x}
  - {name: arm, frame: arm_camera_link, topic: /yolo_arm_detection,
     fov: [1.5, 1.0], range: [0.1, 1.5], rate: 15, forward: x}

# The real robot's errors against robot.urdf, in the calibration's own parameterisation:
# origin: real origin = nominal origin * Pose3(x, y, z, rpy); angle: real angle = reported + value.
truth:
  - {joint: chest_camera_joint, offset: origin, value: {x: 0.012, y: -0.015, z: 0.018}}
  - {joints: [joint1, joint2, joint3, joint4, joint5, joint6], offset: angle,
     value: [0.012, -0.018, 0.015, -0.010, 0.022, -0.014]}
  - {joint: arm_camera_joint, offset: origin,
     value: {x: 0.008, y: -0.011, z: 0.009, roll: 0.026, pitch: -0.020, yaw: 0.030}}

# The thesis's 15 parameters, written into the generated config.yaml.
calibrate:
  - {joint: chest_camera_joint, offset: origin, free: [x, y, z]}
  - {joints: [joint1, joint2, joint3, joint4, joint5, joint6], offset: angle}
  - {joint: arm_camera_joint, offset: origin, free: [x, y, z, roll, pitch, yaw]}

# Wrist camera looking down at the table from 0.3-0.6 m, from four directions (the thesis's groups A-D).
poses:
  above:      {joint1: 0.04, joint2: -1.29, joint3: 0.45, joint4: 0.10, joint5: 1.40, joint6: 0.95}
  from_left:  {joint1: 0.80, joint2: -0.55, joint3: 0.65, joint4: -0.53, joint5: 1.06, joint6: 1.10}
  from_right: {joint1: -0.86, joint2: -0.70, joint3: 0.49, joint4: 0.36, joint5: 1.28, joint6: -0.88}
  low:        {joint1: -1.19, joint2: -0.91, joint3: 1.00, joint4: 0.93, joint5: 1.20, joint6: 1.33}

scenes:
  sample:
    count: 11                 # scenes, assigned to the groups round-robin
    poses: [2, 3]             # arm poses per scene (the arm moves between them)
    groups:
      A: {centre: above, spread: 0.15}
      B: {centre: from_left, spread: 0.15}
      C: {centre: from_right, spread: 0.15}
      D: {centre: low, spread: 0.15}
  duration: 2.0               # s per pose
  move_time: 1.0              # s between poses (the arm camera reports nothing while moving)
  settle: 0.2
  min_visible: 2              # objects each camera must see in every pose
  clearance: 0.05             # m: moving links stay above the table

objects:
  classes:
    apple: {radius: 0.035, count: [3, 5]}
    orange: {radius: 0.04, count: [0, 1]}
  region: {x: [0.25, 0.5], y: [-0.25, 0.25], table_height: 0.0}
  min_separation: 0.12

noise:
  stereo: {sigma_lateral: 0.003, range_a: 0.002, range_b: 0.004}
  view_sigma: 0.002
  joint_sigma: 0.0001

detector: {surface: true, drop: 0.05, label_flip: 0.03, false_positive: 0.02}

joint_rate: 20
seed: 2025
output:
  dir: sim
  storage: ros1
  detection_msg: thesis
  thesis_package: yolo_msgs
  header: true
  bags: per_scene
  scene_gap: 1.0
