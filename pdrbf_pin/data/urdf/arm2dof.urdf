<?xml version="1.0"?>
<!--
  The 2-DOF planar arm of "Adaptive PD-Based Control of Robot Manipulators with Gravity
  Compensation and RBF Neural Networks", Table 1.

  The arm moves in the world x-z plane; links lie along their local x axis, so q = 0 is
  horizontal. Joint axes are -y: a positive angle lifts the link towards +z, against
  Pinocchio's default gravity (0, 0, -9.81), which makes Pinocchio's generalized gravity
  equal to the paper's eq. (4).

  Table 1:  M1 = M2 = 1.0 kg, L1 = L2 = 1.0 m, d1 = d2 = 0.5 m,
            I1 = I2 = 0.02 kg m^2 (about the COM, for the rotation axis),
            b1 = b2 = 0.05 N m s/rad (joint viscous damping).
  The out-of-plane moments (ixx, izz) do not enter planar motion; ixx is a thin rod's
  (small, positive) and izz equals iyy so that the tensor is physically valid.
-->
<robot name="arm2dof">
  <material name="base_grey"><color rgba="0.4 0.4 0.4 1.0"/></material>
  <material name="link1_blue"><color rgba="0.12 0.47 0.71 1.0"/></material>
  <material name="link2_orange"><color rgba="1.0 0.5 0.05 1.0"/></material>

  <link name="base_link">
    <visual>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <geometry><box size="0.16 0.16 0.1"/></geometry>
      <material name="base_grey"/>
    </visual>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159265358979" upper="3.14159265358979" effort="200" velocity="20"/>
    <dynamics damping="0.05" friction="0.0"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <geometry><box size="1.0 0.05 0.05"/></geometry>
      <material name="link1_blue"/>
    </visual>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159265358979" upper="3.14159265358979" effort="200" velocity="20"/>
    <dynamics damping="0.05" friction="0.0"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <geometry><box size="1.0 0.04 0.04"/></geometry>
      <material name="link2_orange"/>
    </visual>
  </link>

  <joint name="tool_joint" type="fixed">
    <parent link="link2"/>
    <child link="tool"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
  </joint>

  <link name="tool">
    <visual>
      <geometry><sphere radius="0.04"/></geometry>
      <material name="base_grey"/>
    </visual>
  </link>
</robot>
