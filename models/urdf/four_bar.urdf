<?xml version="1.0"?>
<!-- A planar four-bar linkage (in the x-z plane, its joints about y),
     written for this project; same licence as the project. The geometry of
     models/four-bar.toml with a rigid coupler: ground pivots A = (0, 0, 0)
     and D = (1.25, 0, 0); the crank A-B (0.5 m, 0.5 kg) and the rocker D-C
     (1 m, 0.5 kg) upright at q = 0; the coupler B-C (1.346 m, 0.5 kg) from
     B = (0, 0, 0.5) to C = (1.25, 0, 1). A URDF is a tree, so the loop is
     cut at C: the crank and coupler are one branch, the rocker another, and
     the scenario holds the frames coupler_tip and rocker_tip together
     ([[model.robot.closures]]). The bars are uniform rods. -->
<robot name="four_bar">
  <link name="ground"/>
  <joint name="crank_joint" type="revolute">
    <parent link="ground"/>
    <child link="crank"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="20" lower="-3.2" upper="3.2" velocity="10"/>
  </joint>
  <link name="crank">
    <inertial>
      <origin xyz="0 0 0.25" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0104167" ixy="0" ixz="0" iyy="0.0104167" iyz="0" izz="0.0001"/>
    </inertial>
  </link>
  <joint name="coupler_joint" type="revolute">
    <parent link="crank"/>
    <child link="coupler"/>
    <origin xyz="0 0 0.5" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="0" lower="-3.2" upper="3.2" velocity="10"/>
  </joint>
  <link name="coupler">
    <inertial>
      <!-- the rod's axis along the bar: x of this frame, pitched by -asin(0.5 / 1.346) -->
      <origin xyz="0.625 0 0.25" rpy="0 -0.3805063771123649 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0755208" iyz="0" izz="0.0755208"/>
    </inertial>
  </link>
  <joint name="coupler_tip_joint" type="fixed">
    <parent link="coupler"/>
    <child link="coupler_tip"/>
    <origin xyz="1.25 0 0.5" rpy="0 0 0"/>
  </joint>
  <link name="coupler_tip"/>
  <joint name="rocker_joint" type="revolute">
    <parent link="ground"/>
    <child link="rocker"/>
    <origin xyz="1.25 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="0" lower="-3.2" upper="3.2" velocity="10"/>
  </joint>
  <link name="rocker">
    <inertial>
      <origin xyz="0 0 0.5" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0416667" ixy="0" ixz="0" iyy="0.0416667" iyz="0" izz="0.0001"/>
    </inertial>
  </link>
  <joint name="rocker_tip_joint" type="fixed">
    <parent link="rocker"/>
    <child link="rocker_tip"/>
    <origin xyz="0 0 1" rpy="0 0 0"/>
  </joint>
  <link name="rocker_tip"/>
</robot>
