<?xml version="1.0"?>
<!-- One link turning about the vertical axis: gravity does no work, so with a constant
     torque τ the motion is I q̈ = τ - b q̇, whose solution is known in closed form. -->
<robot name="one_link_horizontal">
  <link name="base"/>
  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-100" upper="100" effort="100" velocity="100"/>
    <dynamics damping="0.3"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>
    </inertial>
  </link>
</robot>
