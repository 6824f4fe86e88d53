# Issue 8's scenario family on a Franka Emika Panda (../shared/robots/panda.urdf, outside this
# repository: frankaemika/franka_description, Apache-2.0; see README.md), its two cameras added by
# `mount:`: a stand camera ~1 m from the table and a wrist camera on the hand 0.35-0.6 m from the
# objects; mount errors 2-3 cm / 1-2 deg; encoder jitter 5e-4 rad; half of the stereo variance static
# per view; 5 % label flips, 2 % false positives; 18 scenes (bench/accuracy.py calibrates on the first
# 12, holds out the last 6, and draws the mount errors anew per seed).
#   fgcalib simulate data/families/panda/scenario.yaml --out /tmp/panda
robot:
  urdf: ../../../../shared/robots/panda.urdf   # = ROOT/../shared/robots/panda.urdf
  base_frame: world

cameras:
  - {name: stand, frame: stand_camera_link, topic: /stand_detections, fov: [1.9, 1.1], range: [0.6, 1.6],
     rate: 15, forward: x, mount: {parent: world, xyz: [1.35, 0.0, 0.6], rpy: [0.0, 0.59, 3.141592653589793]}}
  - {name: wrist, frame: wrist_camera_link, topic: /wrist_detections, fov: [1.5, 1.0], range: [0.35, 0.6],
     rate: 15, forward: z, mount: {parent: panda_hand, xyz: [0.05, 0.0, 0.04], rpy: [0.0, 0.0, 0.0],
                                   joint: wrist_camera_mount}}

truth:
  - {joint: stand_camera_link_joint, offset: origin,
     value: {x: 0.018, y: -0.014, z: 0.011, roll: 0.012, pitch: -0.020, yaw: 0.015}}
  - {joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7],
     offset: angle, value: [0.012, -0.018, 0.015, -0.010, 0.022, -0.014, 0.016]}
  - {joint: wrist_camera_mount, offset: origin,
     value: {x: -0.016, y: 0.015, z: 0.012, roll: -0.018, pitch: 0.011, yaw: 0.016}}

calibrate:
  - {joint: stand_camera_link_joint, offset: origin, free: [x, y, z, roll, pitch, yaw]}
  - {joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7],
     offset: angle}
  - {joint: wrist_camera_mount, offset: origin, free: [x, y, z, roll, pitch, yaw]}

# the wrist camera ~0.47 m from the table centre (0.5, 0, 0.035): from above, both sides, and from beyond it
poses:
  above:      {panda_joint1: 0.0, panda_joint2: -0.35, panda_joint3: 0.0, panda_joint4: -2.161, panda_joint5: 0.0, panda_joint6: 1.811, panda_joint7: 0.785}
  from_left:  {panda_joint1: 0.444, panda_joint2: 0.118, panda_joint3: 0.319, panda_joint4: -1.887, panda_joint5: -0.599, panda_joint6: 1.483, panda_joint7: 0.823}
  from_right: {panda_joint1: -0.444, panda_joint2: 0.118, panda_joint3: -0.319, panda_joint4: -1.887, panda_joint5: 0.599, panda_joint6: 1.483, panda_joint7: 0.747}
  far:        {panda_joint1: 0.0, panda_joint2: 1.012, panda_joint3: 0.0, panda_joint4: -0.489, panda_joint5: 0.0, panda_joint6: 0.865, panda_joint7: 0.785}

scenes:
  sample:
    count: 18
    poses: [2, 3]
    groups:
      A: {centre: above, spread: 0.12}
      B: {centre: from_left, spread: 0.12}
      C: {centre: from_right, spread: 0.12}
      D: {centre: far, spread: 0.12}
  duration: 2.0
  move_time: 1.0
  settle: 0.2
  min_visible: 2
  clearance: 0.05

objects:
  classes:
    apple: {radius: 0.035, count: [2, 3]}
    orange: {radius: 0.04, count: [1, 2]}
    lime: {radius: 0.03, count: [0, 1]}
  region: {x: [0.35, 0.65], y: [-0.2, 0.2], table_height: 0.0}
  min_separation: 0.12

noise:
  stereo: {sigma_lateral: 0.003, range_a: 0.002, range_b: 0.004}
  view_sigma: 0.001
  static_share: 0.5
  joint_sigma: 0.0005

detector: {surface: true, drop: 0.05, label_flip: 0.05, false_positive: 0.02}

joint_rate: 20
seed: 1
