<?xml version="1.0"?>
<!-- An example 4-joint arm for uvms_gym's URDF arm documentation, written for this package (no real
     arm): a slew, an elevation, an elbow and a wrist roll, then a fixed tool link as tip. Its joint
     geometry is the ARM 5E Micro's DH table of the default spec, written as URDF joint origins; the
     masses and inertias are made up (solid cylinders along each link, about 8.3 kg in all). -->
<robot name="example_arm4">
  <link name="base_link">
    <inertial><origin xyz="0 0 -0.02"/><mass value="0.5"/>
      <inertia ixx="5e-4" ixy="0" ixz="0" iyy="5e-4" iyz="0" izz="8e-4"/></inertial>
  </link>
  <link name="slew_link">
    <inertial><origin xyz="0.05 0 0"/><mass value="1.0"/>
      <inertia ixx="1.25e-3" ixy="0" ixz="0" iyy="1.458e-3" iyz="0" izz="1.458e-3"/></inertial>
  </link>
  <link name="upper_arm">
    <inertial><origin xyz="0.13 0 0"/><mass value="4.0"/>
      <inertia ixx="4.05e-3" ixy="0" ixz="0" iyy="2.456e-2" iyz="0" izz="2.456e-2"/></inertial>
  </link>
  <link name="forearm">
    <inertial><origin xyz="0.045 0 0"/><mass value="1.5"/>
      <inertia ixx="1.2e-3" ixy="0" ixz="0" iyy="1.613e-3" iyz="0" izz="1.613e-3"/></inertial>
  </link>
  <link name="wrist">
    <inertial><origin xyz="0 0 0.145"/><mass value="1.0"/>
      <inertia ixx="7.315e-3" ixy="0" ixz="0" iyy="7.315e-3" iyz="0" izz="6.13e-4"/></inertial>
  </link>
  <link name="tool">
    <inertial><origin xyz="0 0 0.03"/><mass value="0.3"/>
      <inertia ixx="2e-4" ixy="0" ixz="0" iyy="2e-4" iyz="0" izz="1e-4"/></inertial>
  </link>

  <joint name="slew" type="revolute">
    <parent link="base_link"/><child link="slew_link"/><origin xyz="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-0.52" upper="1.46" effort="30" velocity="1"/>
  </joint>
  <joint name="elevation" type="revolute">
    <parent link="slew_link"/><child link="upper_arm"/><origin xyz="0.1 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.1471" upper="1.314" effort="70" velocity="1"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm"/><child link="forearm"/><origin xyz="0.26 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.297" upper="0.73" effort="40" velocity="1"/>
  </joint>
  <joint name="wrist_roll" type="revolute">
    <parent link="forearm"/><child link="wrist"/><origin xyz="0.09 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" effort="10" velocity="1"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="wrist"/><child link="tool"/><origin xyz="0 0 0.29"/>
  </joint>
</robot>
