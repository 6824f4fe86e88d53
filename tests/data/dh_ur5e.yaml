# UR5e, standard DH, from Universal Robots' published table ("DH parameters for calculations of
# kinematics and dynamics", universal-robots.com support article; UR5e row).
robot: ur5e
convention: standard
base_frame: base_link
joints:
  - {name: shoulder_pan_joint, a: 0.0, alpha: 1.5707963267948966, d: 0.1625, theta: 0.0, limits: [-6.283185307179586, 6.283185307179586]}
  - {name: shoulder_lift_joint, a: -0.425, alpha: 0.0, d: 0.0, theta: 0.0, limits: [-6.283185307179586, 6.283185307179586]}
  - {name: elbow_joint, a: -0.3922, alpha: 0.0, d: 0.0, theta: 0.0, limits: [-3.141592653589793, 3.141592653589793]}
  - {name: wrist_1_joint, a: 0.0, alpha: 1.5707963267948966, d: 0.1333, theta: 0.0, limits: [-6.283185307179586, 6.283185307179586]}
  - {name: wrist_2_joint, a: 0.0, alpha: -1.5707963267948966, d: 0.0997, theta: 0.0, limits: [-6.283185307179586, 6.283185307179586]}
  - {name: wrist_3_joint, a: 0.0, alpha: 0.0, d: 0.0996, theta: 0.0, limits: [-6.283185307179586, 6.283185307179586]}
