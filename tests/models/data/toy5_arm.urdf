<?xml version="1.0"?>
<!-- A made-up 5-joint arm for the URDF tests (authored for uvms_gym; no real arm). It has what real
     URDFs have: masses on the base and on fixed links, off-axis centres of mass, full inertias with
     products, rpy joint origins, a non-principal and a negative axis, a continuous joint, a fixed
     tool link as tip, and beyond the tip a prismatic and a mimic gripper joint and mesh paths. -->
<robot name="toy5">
  <link name="base_link">
    <inertial><origin xyz="-0.03 0.01 0.02"/><mass value="0.4"/>
      <inertia ixx="4e-4" ixy="1e-5" ixz="0" iyy="5e-4" iyz="0" izz="3e-4"/></inertial>
    <visual><geometry><mesh filename="package://toy5/meshes/base.stl"/></geometry></visual>
  </link>
  <link name="plate">
    <inertial><origin xyz="0 0 0.01" rpy="0 0.2 0"/><mass value="0.1"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="2e-5"/></inertial>
  </link>
  <link name="l1">
    <inertial><origin xyz="0.01 0.005 0.03"/><mass value="0.5"/>
      <inertia ixx="3e-4" ixy="2e-5" ixz="-1e-5" iyy="3e-4" iyz="1e-5" izz="1e-4"/></inertial>
    <visual><geometry><mesh filename="$(find toy5)/meshes/l1.dae"/></geometry></visual>
  </link>
  <link name="l2">
    <inertial><origin xyz="0.12 0.01 -0.004" rpy="0.1 0 0.3"/><mass value="1.2"/>
      <inertia ixx="2e-4" ixy="0" ixz="0" iyy="4e-3" iyz="0" izz="4e-3"/></inertial>
  </link>
  <link name="l3">
    <inertial><origin xyz="0.05 -0.01 0.02"/><mass value="0.6"/>
      <inertia ixx="1e-4" ixy="1e-5" ixz="2e-5" iyy="9e-4" iyz="0" izz="9e-4"/></inertial>
  </link>
  <link name="camera">
    <inertial><origin xyz="0.01 0.02 0"/><mass value="0.15"/>
      <inertia ixx="2e-5" ixy="0" ixz="0" iyy="2e-5" iyz="0" izz="2e-5"/></inertial>
  </link>
  <link name="l4">
    <inertial><origin xyz="0 0.003 0.04"/><mass value="0.3"/>
      <inertia ixx="2e-4" ixy="0" ixz="0" iyy="2e-4" iyz="0" izz="5e-5"/></inertial>
  </link>
  <link name="l5">
    <inertial><origin xyz="0.02 0 0.01"/><mass value="0.2"/>
      <inertia ixx="3e-5" ixy="0" ixz="0" iyy="4e-5" iyz="0" izz="4e-5"/></inertial>
  </link>
  <link name="tool">
    <inertial><origin xyz="0.015 0 0"/><mass value="0.08"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
  </link>
  <link name="jaw_left"><inertial><mass value="0.02"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial></link>
  <link name="jaw_right"><inertial><mass value="0.02"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial></link>

  <joint name="plate_joint" type="fixed">
    <parent link="base_link"/><child link="plate"/><origin xyz="0.01 0 0.02" rpy="0 0 0.1"/>
  </joint>
  <joint name="j1" type="revolute">
    <parent link="plate"/><child link="l1"/><origin xyz="0 0 0.03"/><axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="12" velocity="1"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="l1"/><child link="l2"/><origin xyz="0.02 0 0.05" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.8" effort="20" velocity="1"/>
  </joint>
  <joint name="j3" type="revolute">
    <parent link="l2"/><child link="l3"/><origin xyz="0.25 0 0" rpy="0 0 -0.4"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-2.0" upper="2.0" effort="15" velocity="1"/>
  </joint>
  <joint name="camera_joint" type="fixed">
    <parent link="l3"/><child link="camera"/><origin xyz="0.1 0 0.02" rpy="0.3 0 0"/>
  </joint>
  <joint name="j4" type="revolute">
    <parent link="camera"/><child link="l4"/><origin xyz="0.08 0 -0.02" rpy="0 1.5707963267948966 0"/><axis xyz="0 0 -1"/>
    <limit lower="-3.0" upper="3.0" effort="6" velocity="1"/>
  </joint>
  <joint name="j5" type="continuous">
    <parent link="l4"/><child link="l5"/><origin xyz="0 0 0.09" rpy="0 -0.5 0.2"/><axis xyz="1 0 0"/>
    <limit effort="4" velocity="1"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="l5"/><child link="tool"/><origin xyz="0.06 0.01 0" rpy="0 0 0.25"/>
  </joint>
  <joint name="jaw_slide" type="prismatic">
    <parent link="tool"/><child link="jaw_left"/><origin xyz="0.03 0 0"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.02" effort="10" velocity="1"/>
  </joint>
  <joint name="jaw_mimic" type="revolute">
    <parent link="tool"/><child link="jaw_right"/><origin xyz="0.03 0 0"/><axis xyz="0 0 1"/>
    <limit lower="0" upper="0.5" effort="1" velocity="1"/><mimic joint="jaw_slide" multiplier="10"/>
  </joint>
</robot>
