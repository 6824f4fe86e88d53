# Universal Robots UR5e, standard DH (Denavit-Hartenberg) parameters as Universal Robots publishes them:
# "DH parameters for calculations of kinematics and dynamics", Universal Robots support article
# (universal-robots.com/articles/ur/application-installation/dh-parameters-for-calculations-of-kinematics-and-dynamics/),
# UR5e row: d1 = 0.1625, a2 = -0.425, a3 = -0.3922, d4 = 0.1333, d5 = 0.0997, d6 = 0.0996 (m),
# alpha = [pi/2, 0, 0, pi/2, -pi/2, 0] (rad), theta = 0. The same numbers are in ROS-Industrial's
# ur_description (config/ur5e/default_kinematics.yaml's nominal values). Joint names as UR's ROS driver
# reports them; limits from UR's data sheet (+-360 deg, the elbow +-180 deg).
# Write the URDF with:  fgcalib urdf-from-dh data/families/ur5e/ur5e_dh.yaml --out data/families/ur5e/ur5e.urdf
robot: ur5e
convention: standard
base_frame: base_link
flange: tool0
joints:
  - {name: shoulder_pan_joint, a: 0.0, alpha: 1.5707963267948966, d: 0.1625, theta: 0.0, limits: [-6.283185307179586, 6.283185307179586]}
  - {name: shoulder_lift_joint, a: -0.425, alpha: 0.0, d: 0.0, theta: 0.0, limits: [-6.283185307179586, 6.283185307179586]}
  - {name: elbow_joint, a: -0.3922, alpha: 0.0, d: 0.0, theta: 0.0, limits: [-3.141592653589793, 3.141592653589793]}
  - {name: wrist_1_joint, a: 0.0, alpha: 1.5707963267948966, d: 0.1333, theta: 0.0, limits: [-6.283185307179586, 6.283185307179586]}
  - {name: wrist_2_joint, a: 0.0, alpha: -1.5707963267948966, d: 0.0997, theta: 0.0, limits: [-6.283185307179586, 6.283185307179586]}
  - {name: wrist_3_joint, a: 0.0, alpha: 0.0, d: 0.0996, theta: 0.0, limits: [-6.283185307179586, 6.283185307179586]}
