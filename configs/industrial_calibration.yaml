# Real data: ros-industrial/industrial_calibration's kinematic calibration example (commit fe62b7c9b7b3,
# Apache-2.0; examples/kinematic_calibration.cpp and examples/data/kinematic_calibration/): a two-axis part
# positioner with a calibration target on its last link, seen by a metrology sensor on a stand that
# measures the target's 6-DOF pose. 205 measurements from 2020, read from ../shared (not copied here).
#   fgcalib run configs/industrial_calibration.yaml
# The positioner is industrial_calibration_dh.yaml through `fgcalib urdf-from-dh`, with the camera stand
# appended (industrial_calibration.urdf); the stand's pose and the target's pose on the last link are
# estimated from upstream's initial guesses (pose_initial_guesses.yaml), with loose priors; the DH
# parameters of the positioner's second row (d2, theta2 on joint j2's origin, a2, alpha2 on the flange)
# are free with upstream's small priors (0.005) -- the data cannot tell them from the target's mount
# (docs/model.md, "Pose observations": calibration.yaml's observability names the null directions).
# tests/test_industrial_calibration.py checks the fit, the cross-validation and the gauges.
robot:
  urdf: industrial_calibration.urdf
  base_frame: positioner_base
bags:
  - path: ../../shared/data/external/industrial_calibration_kinematic/measurements.yaml
    format: measurements
    scene_gap: null                     # one scene: the target never leaves the positioner
    mapping:
      keys: stamp                       # the entry keys are Unix times (s)
      joints:
        target_joints: [j1, j2]         # the positioner's two joint angles (rad)
        camera_joints: []               # the camera chain is empty (a stand)
      observations:
        - {key: pose, kind: pose, topic: /metrology/target_pose, label: target}
cameras:
  - {name: metrology, frame: metrology_camera, topic: /metrology/target_pose, observation: pose}
landmarks:
  - name: target                        # its frame on the positioner's last link; upstream's guess
    kind: attached
    link: ic_positioner_flange
    labels: [target]
    xyz: [0.17, -0.65, 0.5]
    rpy: [1.5707963267948968, -0.20000119387833834, -1.5707963267948968]
    free: [x, y, z, roll, pitch, yaw]
    prior_translation: 0.5
    prior_rotation: 0.5
parameters:
  - {joint: metrology_camera_joint, offset: origin, prior_translation: 0.5, prior_rotation: 0.5}
  - {joint: j2, offset: origin, free: [z, yaw], prior_translation: 0.005, prior_rotation: 0.005}        # d2, theta2
  - {joint: flange, offset: origin, free: [x, roll], prior_translation: 0.005, prior_rotation: 0.005}   # a2, alpha2
noise:
  pose_position: 0.0003                 # m per axis of a measured pose
  pose_rotation: 0.0005                 # rad per axis
solver:
  robust: none                          # plain least squares, as upstream
output:
  dir: ../out/industrial_calibration
