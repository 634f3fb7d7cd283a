<?xml version="1.0"?>
<!-- A 3D gantry crane, written for this project; same licence as the
     project. A bridge on rails along x carries a trolley along y; from the
     trolley a cable of 1 m hangs the payload on two passive swing joints
     (about x, then about y: a gimbal at the trolley). The bridge and the
     trolley are driven by effort; the swing joints are not. -->
<robot name="gantry_crane">
  <link name="world"/>
  <joint name="bridge_joint" type="prismatic">
    <parent link="world"/>
    <child link="bridge"/>
    <origin xyz="0 0 2" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit effort="500" lower="-5" upper="5" velocity="2"/>
  </joint>
  <link name="bridge">
    <inertial>
      <mass value="20.0"/>
      <inertia ixx="2.0" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="2.0"/>
    </inertial>
  </link>
  <joint name="trolley_joint" type="prismatic">
    <parent link="bridge"/>
    <child link="trolley"/>
    <axis xyz="0 1 0"/>
    <limit effort="500" lower="-2" upper="2" velocity="2"/>
  </joint>
  <link name="trolley">
    <inertial>
      <mass value="5.0"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/>
    </inertial>
  </link>
  <joint name="swing_x" type="continuous">
    <parent link="trolley"/>
    <child link="gimbal"/>
    <axis xyz="1 0 0"/>
  </joint>
  <!-- The gimbal ring between the two swing axes. -->
  <link name="gimbal">
    <inertial>
      <mass value="0.1"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
  </link>
  <joint name="swing_y" type="continuous">
    <parent link="gimbal"/>
    <child link="cable"/>
    <axis xyz="0 1 0"/>
  </joint>
  <link name="cable">
    <inertial>
      <origin xyz="0 0 -1" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.002"/>
    </inertial>
  </link>
  <joint name="hook_joint" type="fixed">
    <parent link="cable"/>
    <child link="payload"/>
    <origin xyz="0 0 -1" rpy="0 0 0"/>
  </joint>
  <link name="payload"/>
  <ros2_control name="gantry" type="system">
    <joint name="bridge_joint">
      <command_interface name="effort"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
    </joint>
    <joint name="trolley_joint">
      <command_interface name="effort"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
    </joint>
    <joint name="swing_x">
      <state_interface name="position"/>
      <state_interface name="velocity"/>
    </joint>
    <joint name="swing_y">
      <state_interface name="position"/>
      <state_interface name="velocity"/>
    </joint>
  </ros2_control>
</robot>
