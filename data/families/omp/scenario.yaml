# Issue 8's scenario family on the demo robot (the OM-P of data/demo, its chest and arm cameras as in
# data/demo/scenario.yaml): mount errors 2-3 cm / 1-2 deg on both mounts (both calibrated in all six
# axes); encoder jitter 5e-4 rad; half of the stereo variance static per view; 5 % label flips, 2 %
# false positives; 18 scenes (bench/accuracy.py calibrates on the first 12, holds out the last 6, and
# draws the mount errors anew per seed).
#   fgcalib simulate data/families/omp/scenario.yaml --out /tmp/omp
robot:
  urdf: ../../demo/robot.urdf
  base_frame: robot_base_link

cameras:
  - {name: chest, frame: chest_camera_link, topic: /yolo_chest_detection,
     fov: [1.9, 1.1], range: [0.3, 2.5], rate: 15, forward: x}
  - {name: arm, frame: arm_camera_link, topic: /yolo_arm_detection,
     fov: [1.5, 1.0], range: [0.1, 1.5], rate: 15, forward: x}

# The real robot's errors against robot.urdf, in the calibration's own parameterisation:
# origin: real origin = nominal origin * Pose3(x, y, z, rpy); angle: real angle = reported + value.
truth:
  - {joint: chest_camera_joint, offset: origin,
     value: {x: 0.018, y: -0.014, z: 0.011, roll: 0.012, pitch: -0.020, yaw: 0.015}}
  - {joints: [joint1, joint2, joint3, joint4, joint5, joint6], offset: angle,
     value: [0.012, -0.018, 0.015, -0.010, 0.022, -0.014]}
  - {joint: arm_camera_joint, offset: origin,
     value: {x: -0.016, y: 0.015, z: 0.012, roll: -0.018, pitch: 0.011, yaw: 0.016}}

# The thesis's 15 parameters with the chest mount's rotation freed too.
calibrate:
  - {joint: chest_camera_joint, offset: origin, free: [x, y, z, roll, pitch, yaw]}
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
    count: 18                 # scenes, assigned to the groups round-robin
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
    apple: {radius: 0.035, count: [2, 3]}
    orange: {radius: 0.04, count: [1, 2]}
    lime: {radius: 0.03, count: [0, 1]}
  region: {x: [0.25, 0.5], y: [-0.25, 0.25], table_height: 0.0}
  min_separation: 0.12

noise:
  stereo: {sigma_lateral: 0.003, range_a: 0.002, range_b: 0.004}
  view_sigma: 0.001
  static_share: 0.5
  joint_sigma: 0.0005

detector: {surface: true, drop: 0.05, label_flip: 0.05, false_positive: 0.02}

joint_rate: 20
seed: 1
