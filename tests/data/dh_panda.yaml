# Franka Emika Panda, modified (Craig) DH, from Franka's published table (Franka Control Interface
# documentation, "Robot and interface specifications", Denavit-Hartenberg parameters); row i gives
# a_{i-1}, alpha_{i-1}, d_i, theta_i; the flange is d = 0.107 past frame 7.
robot: panda
convention: modified
joints:
  - {name: panda_joint1, a: 0.0, alpha: 0.0, d: 0.333, theta: 0.0, limits: [-2.8973, 2.8973]}
  - {name: panda_joint2, a: 0.0, alpha: -1.5707963267948966, d: 0.0, theta: 0.0, limits: [-1.7628, 1.7628]}
  - {name: panda_joint3, a: 0.0, alpha: 1.5707963267948966, d: 0.316, theta: 0.0, limits: [-2.8973, 2.8973]}
  - {name: panda_joint4, a: 0.0825, alpha: 1.5707963267948966, d: 0.0, theta: 0.0, limits: [-3.0718, -0.0698]}
  - {name: panda_joint5, a: -0.0825, alpha: -1.5707963267948966, d: 0.384, theta: 0.0, limits: [-2.8973, 2.8973]}
  - {name: panda_joint6, a: 0.0, alpha: 1.5707963267948966, d: 0.0, theta: 0.0, limits: [-0.0175, 3.7525]}
  - {name: panda_joint7, a: 0.088, alpha: 1.5707963267948966, d: 0.0, theta: 0.0, limits: [-2.8973, 2.8973]}
tool: {name: panda_flange_d107, xyz: [0.0, 0.0, 0.107], rpy: [0.0, 0.0, 0.0]}
