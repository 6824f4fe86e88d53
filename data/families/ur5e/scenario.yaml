# Issue 8's scenario family on a Universal Robots UR5e (its URDF written from UR's published DH table,
# ur5e_dh.yaml; see README.md): a stand camera ~1 m from the table, a wrist camera 0.35-0.6 m from the
# objects; mount errors 2-3 cm / 1-2 deg; encoder jitter 5e-4 rad; half of the stereo variance static
# per view; 5 % label flips, 2 % false positives; 18 scenes (bench/accuracy.py calibrates on the first
# 12 and holds out the last 6, and draws the mount errors anew per seed).
#   fgcalib simulate data/families/ur5e/scenario.yaml --out /tmp/ur5e
robot:
  urdf: ur5e.urdf
  base_frame: base_link

cameras:
  # a ZED 2-like camera on a stand in front of the table, looking back at it (x forward)
  - {name: stand, frame: stand_camera_link, topic: /stand_detections, fov: [1.9, 1.1], range: [0.6, 1.6],
     rate: 15, forward: x, mount: {parent: base_link, xyz: [1.3, 0.0, 0.6], rpy: [0.0, 0.59, 3.141592653589793]}}
  # a wrist camera beside the tool, optical axis along the flange's z
  - {name: wrist, frame: wrist_camera_link, topic: /wrist_detections, fov: [1.5, 1.0], range: [0.35, 0.6],
     rate: 15, forward: z, mount: {parent: tool0, xyz: [0.0, 0.07, 0.03], rpy: [0.0, 0.0, 0.0]}}

truth:
  - {joint: stand_camera_link_joint, offset: origin,
     value: {x: 0.018, y: -0.014, z: 0.011, roll: 0.012, pitch: -0.020, yaw: 0.015}}
  - {joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint],
     offset: angle, value: [0.012, -0.018, 0.015, -0.010, 0.022, -0.014]}
  - {joint: wrist_camera_link_joint, offset: origin,
     value: {x: -0.016, y: 0.015, z: 0.012, roll: -0.018, pitch: 0.011, yaw: 0.016}}

calibrate:
  - {joint: stand_camera_link_joint, offset: origin, free: [x, y, z, roll, pitch, yaw]}
  - {joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint],
     offset: angle}
  - {joint: wrist_camera_link_joint, offset: origin, free: [x, y, z, roll, pitch, yaw]}

# the wrist camera ~0.47 m from the table centre (0.45, 0, 0.035), from above, both sides and low in front
poses:
  above:      {shoulder_pan_joint: 0.31, shoulder_lift_joint: -2.96, elbow_joint: 1.287, wrist_1_joint: 0.101, wrist_2_joint: -1.571, wrist_3_joint: 0.057}
  from_left:  {shoulder_pan_joint: -2.557, shoulder_lift_joint: -1.215, elbow_joint: 1.436, wrist_1_joint: -1.379, wrist_2_joint: -2.216, wrist_3_joint: -0.362}
  from_right: {shoulder_pan_joint: 2.082, shoulder_lift_joint: -1.242, elbow_joint: 1.439, wrist_1_joint: -1.115, wrist_2_joint: -1.173, wrist_3_joint: 0.412}
  low:        {shoulder_pan_joint: 0.432, shoulder_lift_joint: -2.811, elbow_joint: 2.289, wrist_1_joint: -0.186, wrist_2_joint: -1.312, wrist_3_joint: -1.517}

scenes:
  sample:
    count: 18
    poses: [2, 3]
    groups:
      A: {centre: above, spread: 0.12}
      B: {centre: from_left, spread: 0.12}
      C: {centre: from_right, spread: 0.12}
      D: {centre: low, spread: 0.12}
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
  region: {x: [0.3, 0.6], y: [-0.2, 0.2], table_height: 0.0}
  min_separation: 0.12

noise:
  stereo: {sigma_lateral: 0.003, range_a: 0.002, range_b: 0.004}
  view_sigma: 0.001
  static_share: 0.5
  joint_sigma: 0.0005

detector: {surface: true, drop: 0.05, label_flip: 0.05, false_positive: 0.02}

joint_rate: 20
seed: 1
