<?xml version="1.0" encoding="utf-8"?>
<robot name="open_manipulator_p_fgcalib_demo">
  <!-- fg_calib simulate: the REAL robot of this dataset = the nominal URDF with the true offsets of truth.yaml (angle offsets baked into the origins); drive it with the reported /joint_states --><!-- Derived from ROBOTIS-GIT/open_manipulator_p @ 47b99deeb644ef94b8c96a40c63970671e4a85f9,
       open_manipulator_p_description/urdf (Apache-2.0, Copyright ROBOTIS), kinematics only.
       Changes for the fg_calib demo: the root link "world" is renamed "robot_base_link" (the thesis's
       base frame), and a camera stand ("chest", ZED 2) and an arm camera (ZED mini) are added as
       fixed joints. Their mount poses are NOT published by the thesis: the values below are assumed,
       plausible for a stand behind the arm looking down at a table in front of it and a camera on the
       wrist looking along the tool axis. Camera frames are x-forward (ROS body convention, as the
       ZED wrapper's *_camera_link frames). -->
  <link name="robot_base_link" />
  <link name="link1" />
  <link name="link2" />
  <link name="link3" />
  <link name="link4" />
  <link name="link5" />
  <link name="link6" />
  <link name="end_link" />
  <joint name="world_fixed" type="fixed">
    <parent link="robot_base_link" />
    <child link="link1" />
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0" />
  </joint>
  <joint name="joint1" type="revolute">
    <parent link="link1" />
    <child link="link2" />
    <origin xyz="0 0 0.126" rpy="0 0 0.012000000000000002" />
    <axis xyz="0 0 1" />
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" effort="1000.0" velocity="6.5" />
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link2" />
    <child link="link3" />
    <origin xyz="0 0.069 0.033" rpy="0 -0.018 0" />
    <axis xyz="0 1 0" />
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" effort="1000.0" velocity="6.5" />
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="link3" />
    <child link="link4" />
    <origin xyz="0.03 -0.0115 0.264" rpy="0 0.015 0" />
    <axis xyz="0 1 0" />
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" effort="1000.0" velocity="6.5" />
  </joint>
  <joint name="joint4" type="revolute">
    <parent link="link4" />
    <child link="link5" />
    <origin xyz="0.195 -0.0575 0.03" rpy="-0.01 0 0" />
    <axis xyz="1 0 0" />
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" effort="1000.0" velocity="6.5" />
  </joint>
  <joint name="joint5" type="revolute">
    <parent link="link5" />
    <child link="link6" />
    <origin xyz="0.063 0.045 0" rpy="0 0.022 0" />
    <axis xyz="0 1 0" />
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" effort="1000.0" velocity="6.5" />
  </joint>
  <joint name="joint6" type="revolute">
    <parent link="link6" />
    <child link="end_link" />
    <origin xyz="0.123 -0.045 0" rpy="-0.013999999999999999 0 0" />
    <axis xyz="1 0 0" />
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" effort="1000.0" velocity="6.5" />
  </joint>
  <link name="chest_stand_link" />
  <link name="chest_camera_link" />
  <link name="chest_camera_left_frame" />
  <link name="arm_camera_link" />
  <joint name="chest_stand_joint" type="fixed">
    <parent link="robot_base_link" />
    <child link="chest_stand_link" />
    <origin xyz="-0.2 0.0 0.0" rpy="0.0 0.0 0.0" />
  </joint>
  <joint name="chest_camera_joint" type="fixed">
    <parent link="chest_stand_link" />
    <child link="chest_camera_link" />
    <origin xyz="0.021272890148357395 -0.015 0.7039324476774547" rpy="0 0.8 0" />
  </joint>
  <joint name="chest_camera_left_joint" type="fixed">
    <parent link="chest_camera_link" />
    <child link="chest_camera_left_frame" />
    <origin xyz="0.0 0.06 0.0" rpy="0.0 0.0 0.0" />
  </joint>
  <joint name="arm_camera_joint" type="fixed">
    <parent link="end_link" />
    <child link="arm_camera_link" />
    <origin xyz="0.038 -0.011 0.06899999999999999" rpy="0.026 -0.02 0.03" />
  </joint>
</robot>
