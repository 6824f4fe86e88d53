<?xml version="1.0"?>
<!-- written by fgcalib urdf-from-dh from industrial_calibration_dh.yaml (standard DH): each DH row is a joint with axis z whose origin holds the row's constant transform (docs/config.md, "DH tables") -->
<!-- ros-industrial/industrial_calibration (commit fe62b7c9b7b3, Apache-2.0), examples/kinematic_calibration.cpp: its two-axis positioner as a DH table (industrial_calibration_dh.yaml), then the metrology camera's stand appended by fg_calib.robot.add_fixed_frames at upstream's initial guess (pose_initial_guesses.yaml: world_T_camera (2.2, 0.7, 1.075, identity)) expressed in the positioner base: world_T_base = Trans(2.2, 0, 1.6) Rx(pi/2) -->
<robot name="ic_positioner">
  <link name="positioner_base"/>
  <link name="ic_positioner_link1"/>
  <joint name="j1" type="revolute">
    <parent link="positioner_base"/>
    <child link="ic_positioner_link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="0" velocity="0"/>
  </joint>
  <link name="ic_positioner_link2"/>
  <joint name="j2" type="revolute">
    <parent link="ic_positioner_link1"/>
    <child link="ic_positioner_link2"/>
    <origin xyz="0 -0.475 0" rpy="-1.5707963267948966 -1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="0" velocity="0"/>
  </joint>
  <link name="ic_positioner_flange"/>
  <joint name="flange" type="fixed">
    <parent link="ic_positioner_link2"/>
    <child link="ic_positioner_flange"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <!-- added by fg_calib: camera mount metrology_camera on positioner_base -->
  <link name="metrology_camera"/>
  <joint name="metrology_camera_joint" type="fixed">
    <parent link="positioner_base"/>
    <child link="metrology_camera"/>
    <origin xyz="0 -0.5250000000000001 -0.7000000000000001" rpy="-1.5707963267948966 0 0"/>
  </joint>
</robot>
