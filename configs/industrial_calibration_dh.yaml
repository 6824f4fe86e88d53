# The two-axis part positioner of ros-industrial/industrial_calibration's kinematic calibration example
# (examples/kinematic_calibration.cpp, commit fe62b7c9b7b3; Apache-2.0), as a DH table for
# `fgcalib urdf-from-dh` (docs/config.md, "DH tables"). Upstream's rows are [d, theta, r, alpha] with
# T = Tz(d) Rz(theta + q) Tx(r) Rx(alpha): standard DH (Tz and Rz commute), r = a.
# The positioner base (DH frame 0) is the reference frame of the calibration; upstream places it at
# world * Trans(2.2, 0, 1.6) * Rx(pi/2), which only matters for the camera's initial guess (see
# industrial_calibration.urdf). Lengths in m, angles in rad.
robot: ic_positioner
convention: standard
base_frame: positioner_base
joints:
  - {name: j1, d: 0.0, theta: 0.0, a: 0.0, alpha: -1.5707963267948966, limits: [-3.141592653589793, 3.141592653589793]}
  - {name: j2, d: -0.475, theta: -1.5707963267948966, a: 0.0, alpha: 0.0,
     limits: [-6.283185307179586, 6.283185307179586]}
