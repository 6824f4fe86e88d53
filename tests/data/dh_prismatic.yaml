# A made-up SCARA-like arm with a prismatic lift (standard DH), with theta/d offsets and an offset key,
# to test prismatic rows and offsets; not a manufacturer's table.
robot: scara
convention: standard
base_frame: world
joints:
  - {name: j1, a: 0.35, alpha: 0.0, d: 0.4, theta: 0.1}
  - {name: j2, a: 0.3, alpha: 3.141592653589793, d: 0.02, theta: -0.2, offset: 0.05, link: forearm}
  - {name: lift, type: prismatic, a: 0.01, alpha: 0.3, d: 0.05, theta: 0.4, offset: 0.02, limits: [0.0, 0.2]}
  - {name: j4, a: 0.0, alpha: 0.0, d: 0.1, theta: 0.0, limits: [-3.0, 3.0]}
tool: {xyz: [0.01, -0.02, 0.05], rpy: [0.1, 0.2, 0.3]}
