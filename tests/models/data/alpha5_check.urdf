<?xml version="1.0"?>
<!-- Test-only check of the shipped bluerov2_heavy_alpha5 spec's DH arm (authored for uvms_gym).
     Numbers of the Reach Alpha 5 taken from the public description in
     github.com/Robotic-Decision-Making-Lab/alpha, alpha_description/xacro/alpha.urdf.xacro
     (commit 1625a6f6d09729b9b408c79db1f2966f0755f703, MIT licence): joint origins, axes, limits,
     efforts and link inertials. Its yaw offsets 3.14159 and 2.09439 are taken as pi and 2 pi / 3.
     axis_d's lower limit is the true 0.0 its comment gives. The jaws are left out, but a prismatic
     push rod beyond the tip stays, to be ignored. -->
<robot name="alpha5_check">
  <link name="base_link">
    <inertial><mass value="0.0001"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
  </link>
  <link name="m3_inline_link">
    <inertial><mass value="0.341"/><origin xyz="-0.055 0 0"/>
      <inertia ixx="0.0000682" ixy="0" ixz="0" iyy="0.000673" iyz="0" izz="0.000673"/></inertial>
  </link>
  <link name="m2_1_1_link">
    <inertial><mass value="0.194"/><origin xyz="0 0 0.0165"/>
      <inertia ixx="0.000037" ixy="0" ixz="0" iyy="0.000037" iyz="0" izz="0.0000388"/></inertial>
  </link>
  <link name="m2_joint_link">
    <inertial><mass value="0.429"/><origin xyz="-0.02 0 -0.0725"/>
      <inertia ixx="0.0008907" ixy="0" ixz="0" iyy="0.0008907" iyz="0" izz="0.0000858"/></inertial>
  </link>
  <link name="m2_1_2_link">
    <inertial><mass value="0.115"/><origin xyz="0.02 0 0.0165"/>
      <inertia ixx="0.0000219" ixy="0" ixz="0" iyy="0.0000219" iyz="0" izz="0.000023"/></inertial>
  </link>
  <link name="m1_link">
    <inertial><mass value="0.200"/><origin xyz="0 0 0.05"/>
      <inertia ixx="0.0001867" ixy="0" ixz="0" iyy="0.0001867" iyz="0" izz="0.00004"/></inertial>
  </link>
  <link name="ee_base_link">
    <inertial><mass value="0.0001"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
  </link>
  <link name="push_rod">
    <inertial><mass value="0.0001"/><inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
  </link>
  <joint name="base_link_joint" type="fixed"><parent link="base_link"/><child link="m3_inline_link"/><origin rpy="0 0 0"/></joint>
  <joint name="axis_e" type="revolute"><parent link="m3_inline_link"/><child link="m2_1_1_link"/>
    <origin xyz="0 0 0.014"/><axis xyz="0 0 1"/><limit effort="9.0" lower="0.0" upper="6.10" velocity="0.5"/></joint>
  <joint name="axis_d" type="revolute"><parent link="m2_1_1_link"/><child link="m2_joint_link"/>
    <origin xyz="-0.02 0 0.033"/><axis xyz="0 1 0"/><limit effort="9.0" lower="0.0" upper="3.49" velocity="0.5"/></joint>
  <joint name="axis_c" type="revolute"><parent link="m2_joint_link"/><child link="m2_1_2_link"/>
    <origin xyz="-0.04 0 -0.1453" rpy="0 0 3.141592653589793"/><axis xyz="0 1 0"/><limit effort="9.0" lower="0.0" upper="3.22" velocity="0.5"/></joint>
  <joint name="axis_b" type="revolute"><parent link="m2_1_2_link"/><child link="m1_link"/>
    <origin xyz="0.02 0 0.033" rpy="0 0 2.0943951023931953"/><axis xyz="0 0 -1"/><limit effort="9.0" lower="0.0" upper="3.22" velocity="0.5"/></joint>
  <joint name="ee_joint" type="fixed"><parent link="m1_link"/><child link="ee_base_link"/><origin rpy="0 0 0" xyz="0 0 0.09975"/></joint>
  <joint name="axis_a" type="prismatic"><parent link="ee_base_link"/><child link="push_rod"/>
    <origin xyz="0 0 0.009"/><axis xyz="0 0 1"/><limit effort="10" lower="0" upper="0.015" velocity="10"/></joint>
</robot>
