<?xml version="1.0"?>
<!-- A planar double pendulum (swinging in the x-z plane about y), written for
     this project; same licence as the project. Two links of 1 m and 0.8 m,
     the tip a frame. -->
<robot name="double_pendulum">
  <link name="world"/>
  <joint name="shoulder" type="revolute">
    <parent link="world"/>
    <child link="upper"/>
    <origin xyz="0 0 2" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="50" lower="-3.2" upper="3.2" velocity="10"/>
  </joint>
  <link name="upper">
    <inertial>
      <origin xyz="0 0 -0.5" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0837" ixy="0" ixz="0" iyy="0.0837" iyz="0" izz="0.0005"/>
    </inertial>
  </link>
  <joint name="elbow" type="revolute">
    <parent link="upper"/>
    <child link="lower"/>
    <origin xyz="0 0 -1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="50" lower="-3.2" upper="3.2" velocity="10"/>
  </joint>
  <link name="lower">
    <inertial>
      <origin xyz="0 0 -0.4" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.0429" ixy="0" ixz="0" iyy="0.0429" iyz="0" izz="0.0004"/>
    </inertial>
  </link>
  <joint name="tip_joint" type="fixed">
    <parent link="lower"/>
    <child link="tip"/>
    <origin xyz="0 0 -0.8" rpy="0 0 0"/>
  </joint>
  <link name="tip"/>
</robot>
