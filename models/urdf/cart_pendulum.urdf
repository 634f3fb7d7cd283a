<?xml version="1.0"?>
<!-- A cart on a rail (prismatic, damped) carrying a 3D pendulum on a skew,
     continuous, damped pivot, with a wrist at its end; written for this
     project, same licence as the project. Off-diagonal inertias, rotated
     inertial frames, fixed joints with mass to merge, and <ros2_control>
     commanding the cart alone by effort. -->
<robot name="cart_pendulum">
  <link name="world"/>
  <joint name="rail_joint" type="fixed">
    <parent link="world"/>
    <child link="rail"/>
    <origin xyz="0.1 -0.2 0.5" rpy="0 0 0.3"/>
  </joint>
  <link name="rail">
    <inertial>
      <mass value="5"/>
      <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>
    </inertial>
  </link>
  <joint name="cart_joint" type="prismatic">
    <parent link="rail"/>
    <child link="cart"/>
    <axis xyz="1 0 0"/>
    <limit effort="100" lower="-2" upper="2" velocity="5"/>
    <dynamics damping="2.0" friction="0.5"/>
  </joint>
  <link name="cart">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.04"/>
    </inertial>
  </link>
  <joint name="pole_joint" type="continuous">
    <parent link="cart"/>
    <child link="pole"/>
    <origin xyz="0 0.1 0.05" rpy="0.2 -0.1 0.4"/>
    <axis xyz="0.6 0 0.8"/>
    <dynamics damping="0.05"/>
  </joint>
  <link name="pole">
    <inertial>
      <origin xyz="0.02 0.01 0.4" rpy="0.3 0.2 0.1"/>
      <mass value="0.7"/>
      <inertia ixx="0.04" ixy="0.002" ixz="-0.003" iyy="0.035" iyz="0.001" izz="0.012"/>
    </inertial>
  </link>
  <joint name="pole_tip_joint" type="fixed">
    <parent link="pole"/>
    <child link="pole_tip"/>
    <origin xyz="0 0 0.8" rpy="0.5 0 0"/>
  </joint>
  <link name="pole_tip">
    <inertial>
      <origin xyz="0 0.03 0" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
  </link>
  <joint name="wrist" type="revolute">
    <parent link="pole_tip"/>
    <child link="hand"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="5" lower="-3" upper="3" velocity="5"/>
    <dynamics damping="0.01"/>
  </joint>
  <link name="hand">
    <inertial>
      <origin xyz="0.05 0 0.02" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.002" ixy="0.0001" ixz="0" iyy="0.0025" iyz="0" izz="0.001"/>
    </inertial>
  </link>
  <ros2_control name="cart_pendulum" type="system">
    <joint name="cart_joint">
      <command_interface name="effort"/>
      <state_interface name="position"/>
    </joint>
    <joint name="pole_joint">
      <state_interface name="position"/>
    </joint>
  </ros2_control>
</robot>
