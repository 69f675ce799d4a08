<?xml version="1.0"?>
<robot name="diablo">
  <material name="body"><color rgba="0.82 0.84 0.86 1"/></material>
  <material name="dark"><color rgba="0.16 0.17 0.19 1"/></material>
  <material name="accent"><color rgba="0.95 0.55 0.10 1"/></material>
  <material name="tyre"><color rgba="0.08 0.08 0.08 1"/></material>
  <material name="hub"><color rgba="0.55 0.57 0.60 1"/></material>
  <link name="base_link">
    <inertial><origin xyz="0 0 0.04725" rpy="0 0 0"/><mass value="11.639"/><inertia ixx="0.0716" ixy="0" ixz="0" iyy="0.1627" iyz="0" izz="0.1467"/></inertial>
    <visual name="base_link_body_visual"><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="meshes/body.stl"/></geometry><material name="body"/></visual>
    <visual name="base_link_body_trim_visual"><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="meshes/body_trim.stl"/></geometry><material name="dark"/></visual>
    <visual name="base_link_body_eyes_visual"><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="meshes/body_eyes.stl"/></geometry><material name="accent"/></visual>
    <collision><origin xyz="0 0 0.04725" rpy="0 0 0"/><geometry><box size="0.24 0.31 0.1945"/></geometry></collision>
  </link>
  <link name="bar_front">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.01"/><inertia ixx="0.000271083" ixy="0" ixz="0" iyy="6.66667e-07" iyz="0" izz="0.000271083"/></inertial>
    <visual name="bar_front_bar_visual"><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="meshes/bar.stl"/></geometry><material name="dark"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><box size="0.02 0.57 0.02"/></geometry></collision>
  </link>
  <joint name="bar_front_fixed" type="fixed"><parent link="base_link"/><child link="bar_front"/><origin xyz="0.1 0 0.1545" rpy="0 0 0"/></joint>
  <link name="bar_rear">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.01"/><inertia ixx="0.000271083" ixy="0" ixz="0" iyy="6.66667e-07" iyz="0" izz="0.000271083"/></inertial>
    <visual name="bar_rear_bar_visual"><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="meshes/bar.stl"/></geometry><material name="dark"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><box size="0.02 0.57 0.02"/></geometry></collision>
  </link>
  <joint name="bar_rear_fixed" type="fixed"><parent link="base_link"/><child link="bar_rear"/><origin xyz="-0.1 0 0.1545" rpy="0 0 0"/></joint>
  <link name="hip_housing_left">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="1.3837"/><inertia ixx="0.00127992" ixy="0" ixz="0" iyy="0.00172963" iyz="0" izz="0.00127992"/></inertial>
    <visual name="hip_housing_left_hip_housing_visual"><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="meshes/hip_housing.stl"/></geometry><material name="dark"/></visual>
  </link>
  <joint name="hip_housing_left_fixed" type="fixed"><parent link="base_link"/><child link="hip_housing_left"/><origin xyz="0 0.18755 0" rpy="0 0 0"/></joint>
  <link name="thigh_left">
    <inertial><origin xyz="0 0.0125 -0.07" rpy="0 0 0"/><mass value="0.10382"/><inertia ixx="0.000169573" ixy="0" ixz="0" iyy="0.000169573" iyz="0" izz="1.0382e-05"/></inertial>
    <visual name="thigh_left_thigh_visual"><origin xyz="0 0.0385 0" rpy="0 0 0"/><geometry><mesh filename="meshes/thigh.stl"/></geometry><material name="accent"/></visual>
  </link>
  <joint name="hip_left" type="revolute"><parent link="hip_housing_left"/><child link="thigh_left"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="0.174533" upper="1.25664" effort="60" velocity="20"/></joint>
  <link name="shank_left">
    <inertial><origin xyz="0 0.01435 -0.07" rpy="0 0 0"/><mass value="0.18218"/><inertia ixx="0.000297561" ixy="0" ixz="0" iyy="0.000297561" iyz="0" izz="1.8218e-05"/></inertial>
    <visual name="shank_left_shank_visual"><origin xyz="0 -0.0053 0" rpy="0 0 0"/><geometry><mesh filename="meshes/shank.stl"/></geometry><material name="dark"/></visual>
  </link>
  <joint name="knee_left" type="revolute"><parent link="thigh_left"/><child link="shank_left"/><origin xyz="0 0.025 -0.14" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-2.51327" upper="-0.349066" effort="60" velocity="20"/></joint>
  <link name="wheel_left">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="2.9494"/><inertia ixx="0.00693" ixy="0" ixz="0" iyy="0.01257" iyz="0" izz="0.00693"/></inertial>
    <visual name="wheel_left_tyre_visual"><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="meshes/tyre.stl"/></geometry><material name="tyre"/></visual>
    <visual name="wheel_left_hub_visual"><origin xyz="0 0.002 0" rpy="0 0 0"/><geometry><mesh filename="meshes/hub.stl"/></geometry><material name="hub"/></visual>
    <collision><origin xyz="0 0 0" rpy="1.5707963 0 0"/><geometry><cylinder radius="0.0934" length="0.051"/></geometry></collision>
  </link>
  <joint name="wheel_left" type="continuous"><parent link="shank_left"/><child link="wheel_left"/><origin xyz="0 0.0287 -0.14" rpy="0 0 0"/><axis xyz="0 1 0"/><limit effort="10" velocity="40"/></joint>
  <link name="hip_housing_right">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="1.3837"/><inertia ixx="0.00127992" ixy="0" ixz="0" iyy="0.00172963" iyz="0" izz="0.00127992"/></inertial>
    <visual name="hip_housing_right_hip_housing_visual"><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="meshes/hip_housing.stl"/></geometry><material name="dark"/></visual>
  </link>
  <joint name="hip_housing_right_fixed" type="fixed"><parent link="base_link"/><child link="hip_housing_right"/><origin xyz="0 -0.18755 0" rpy="0 0 0"/></joint>
  <link name="thigh_right">
    <inertial><origin xyz="0 -0.0125 -0.07" rpy="0 0 0"/><mass value="0.10382"/><inertia ixx="0.000169573" ixy="0" ixz="0" iyy="0.000169573" iyz="0" izz="1.0382e-05"/></inertial>
    <visual name="thigh_right_thigh_visual"><origin xyz="0 -0.0385 0" rpy="0 0 0"/><geometry><mesh filename="meshes/thigh.stl"/></geometry><material name="accent"/></visual>
  </link>
  <joint name="hip_right" type="revolute"><parent link="hip_housing_right"/><child link="thigh_right"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="0.174533" upper="1.25664" effort="60" velocity="20"/></joint>
  <link name="shank_right">
    <inertial><origin xyz="0 -0.01435 -0.07" rpy="0 0 0"/><mass value="0.18218"/><inertia ixx="0.000297561" ixy="0" ixz="0" iyy="0.000297561" iyz="0" izz="1.8218e-05"/></inertial>
    <visual name="shank_right_shank_visual"><origin xyz="0 0.0053 0" rpy="0 0 0"/><geometry><mesh filename="meshes/shank.stl"/></geometry><material name="dark"/></visual>
  </link>
  <joint name="knee_right" type="revolute"><parent link="thigh_right"/><child link="shank_right"/><origin xyz="0 -0.025 -0.14" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-2.51327" upper="-0.349066" effort="60" velocity="20"/></joint>
  <link name="wheel_right">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="2.9494"/><inertia ixx="0.00693" ixy="0" ixz="0" iyy="0.01257" iyz="0" izz="0.00693"/></inertial>
    <visual name="wheel_right_tyre_visual"><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="meshes/tyre.stl"/></geometry><material name="tyre"/></visual>
    <visual name="wheel_right_hub_visual"><origin xyz="0 -0.002 0" rpy="0 0 0"/><geometry><mesh filename="meshes/hub.stl"/></geometry><material name="hub"/></visual>
    <collision><origin xyz="0 0 0" rpy="1.5707963 0 0"/><geometry><cylinder radius="0.0934" length="0.051"/></geometry></collision>
  </link>
  <joint name="wheel_right" type="continuous"><parent link="shank_right"/><child link="wheel_right"/><origin xyz="0 -0.0287 -0.14" rpy="0 0 0"/><axis xyz="0 1 0"/><limit effort="10" velocity="40"/></joint>
</robot>
