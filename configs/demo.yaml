# fg_calib demo: calibrate the thesis's 15 parameters on the committed simulated OM-P dataset.
#   fgcalib run configs/demo.yaml
# Every key of the schema is shown (docs/config.md); only robot.urdf, bags, cameras and
# parameters are required. Paths are relative to this file. Lengths in m, angles in rad, times in s.
robot:
  urdf: ../data/demo/sim/nominal.urdf     # what we believe the robot is (the truth is in ../data/demo/sim/truth.yaml)
  base_frame: robot_base_link             # optional; default the URDF root
bags:                                     # a list; each entry a file/dir or a glob
  - path: ../data/demo/sim/scenes/*.bag
    group: demo                           # optional tag for per-group reports
    scene_gap: 1.0                        # s with no detection in any stream starts a new scene; null: one scene per bag
kinematics:
  source: joint_states                    # joint_states | tf (angles recovered from /tf through the URDF)
  topic: /joint_states
  sync_tolerance: 0.05                    # s: detections further than this from a joint sample are dropped
  static_tolerance: 0.001                 # rad: joints moving less than this count as still (frames merge into one view)
  stillness: auto                         # auto: still against each joint's measured jitter (the tolerance a floor) | fixed
cameras:                                  # a camera may add its own noise: keys (they replace those of noise: below)
  - {name: chest, frame: chest_camera_link, topic: /yolo_chest_detection}
  - {name: arm, frame: arm_camera_link, topic: /yolo_arm_detection}   # e.g. noise: {sigma_lateral: 0.002}
association:
  labels: strict                          # strict | ignore (the thesis merged all classes)
  gate: 0.10                              # m: views of one object must agree this well under the nominal model
  min_detections: 3                       # frames a camera must see an object in (drops flickering false positives)
  min_score: 0.0                          # drop detections scored below this (the thesis's messages carry no score: 1.0)
  method: predicted                       # predicted (re-associate under each solve's uncertainty) | fixed (the nominal model's gate)
  max_rounds: 6                           # method predicted: at most this many associate -> solve rounds
objects:
  surface_offset: 0.035                   # m along the viewing ray (the thesis's best), or: estimate
  classes:                                # per-class radius (and prior sigma when estimating)
    apple: {radius: 0.035, sigma: 0.01}
    orange: {radius: 0.04, sigma: 0.01}
parameters:                               # the thesis's 15: chest translation, 6 encoder offsets, arm camera 6-DoF
  - {joint: chest_camera_joint, offset: origin, free: [x, y, z]}
  - {joints: [joint1, joint2, joint3, joint4, joint5, joint6], offset: angle}
  - {joint: arm_camera_joint, offset: origin, free: [x, y, z, roll, pitch, yaw]}
landmarks: []                             # fixed / attached targets (markers, LEDs, boards); none: every object is free
priors:
  translation: 0.05                       # m, prior sigma of free translations
  rotation: 0.3927                        # rad (pi/8), prior sigma of free rotations and angle offsets
  bound_translation: null                 # m, barrier bound (null: same as the sigma; the thesis's ±0.05)
  bound_rotation: null                    # rad (null: same as the sigma; the thesis's ±pi/8)
noise:
  model: stereo                           # isotropic | stereo
  sigma: 0.005                            # m, isotropic per-frame sigma (model: isotropic)
  sigma_lateral: 0.003                    # m, across the viewing ray, per frame
  range_a: 0.002                          # m, sigma_range(r) = a + b r^2 along the ray, per frame
  range_b: 0.004                          # 1/m
  view_sigma: 0.002                       # m, an extra isotropic per-view part that does not average down
  static_share: 0.0                       # share of the per-frame noise that repeats in every frame of a view
  static_share_across: null               # the same across the viewing ray (null: static_share)
  estimate: false                         # true: the noise's scale and static shares from the data
  pose_position: 0.001                    # m, per axis of a measured target pose (cameras with observation: pose)
  pose_rotation: 0.001                    # rad, per axis of the same
  pixel_sigma: 1.0                        # px, a 2-D detection's per-frame sigma (cameras with intrinsics)
  pixel_view_sigma: 0.0                   # px, its per-view part that does not average down
solver:
  method: levenberg_marquardt             # levenberg_marquardt | dogleg | gauss_newton
  robust: huber                           # none | huber | cauchy
  robust_k: 2.8                           # kernel width, whitened 3-D residual norm (95% of inliers)
  max_iterations: 100
  relative_tolerance: 1.0e-10             # converged when the error decreases less than this (relative)
  step_tolerance: 1.0e-9                  # m or rad: ... or when no variable moves more than this
output:
  dir: ../out/demo
