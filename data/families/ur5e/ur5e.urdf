<?xml version="1.0"?>
<!-- UR5e kinematics: Universal Robots' published standard DH parameters (universal-robots.com support article "DH parameters for calculations of kinematics and dynamics", UR5e row; see ur5e_dh.yaml beside this file). The URDF was written from them by fgcalib urdf-from-dh; this comment was added by hand. -->
<!-- written by fgcalib urdf-from-dh from data/families/ur5e/ur5e_dh.yaml (standard DH): each DH row is a joint with axis z whose origin holds the row's constant transform (docs/config.md, "DH tables") -->
<robot name="ur5e">
  <link name="base_link"/>
  <link name="ur5e_link1"/>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="ur5e_link1"/>
    <origin xyz="0 0 0.1625" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="0" velocity="0"/>
  </joint>
  <link name="ur5e_link2"/>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="ur5e_link1"/>
    <child link="ur5e_link2"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="0" velocity="0"/>
  </joint>
  <link name="ur5e_link3"/>
  <joint name="elbow_joint" type="revolute">
    <parent link="ur5e_link2"/>
    <child link="ur5e_link3"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="0" velocity="0"/>
  </joint>
  <link name="ur5e_link4"/>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="ur5e_link3"/>
    <child link="ur5e_link4"/>
    <origin xyz="-0.3922 0 0.1333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="0" velocity="0"/>
  </joint>
  <link name="ur5e_link5"/>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="ur5e_link4"/>
    <child link="ur5e_link5"/>
    <origin xyz="0 -0.0997 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="0" velocity="0"/>
  </joint>
  <link name="ur5e_link6"/>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="ur5e_link5"/>
    <child link="ur5e_link6"/>
    <origin xyz="0 0.0996 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="0" velocity="0"/>
  </joint>
  <link name="tool0"/>
  <joint name="flange" type="fixed">
    <parent link="ur5e_link6"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
</robot>
