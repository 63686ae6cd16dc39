<?xml version="1.0"?>
<!-- The held-out test platform's arm (tests only, not shipped): a plausible 6-function hydraulic arm
     written for uvms_gym's tests, no real product. Every number is an ASSUMPTION: joint layout of a
     typical work-class slave arm (slew, shoulder, elbow, wrist pitch, wrist yaw, continuous wrist
     roll), link lengths 0.16 / 0.72 / 0.65 / 0.12 / 0.10 m, about 90 kg in all, each link a solid
     cylinder of its mass along its x axis (the base along z). The arm base frame is x fore, y
     starboard, z down. A two-jaw gripper (revolute side branches of gripper_base, one with a fixed
     pad) and a camera fixed to gripper_base hang off the tip. -->
<robot name="heldout_arm6">
  <link name="base">
    <inertial><origin xyz="0 0 0.03"/><mass value="14.0"/>
      <inertia ixx="0.0518" ixy="0" ixz="0" iyy="0.0518" iyz="0" izz="0.07"/></inertial>
  </link>
  <link name="slew_link">
    <inertial><origin xyz="0.08 0 0.03"/><mass value="12.0"/>
      <inertia ixx="0.0486" ixy="0" ixz="0" iyy="0.0643" iyz="0" izz="0.0643"/></inertial>
  </link>
  <link name="upper_arm">
    <inertial><origin xyz="0.36 0 0"/><mass value="24.0"/>
      <inertia ixx="0.0768" ixy="0" ixz="0" iyy="1.0752" iyz="0" izz="1.0752"/></inertial>
  </link>
  <link name="forearm">
    <inertial><origin xyz="0.3 0 0"/><mass value="16.0"/>
      <inertia ixx="0.0392" ixy="0" ixz="0" iyy="0.582933" iyz="0" izz="0.582933"/></inertial>
  </link>
  <link name="wrist_pitch_link">
    <inertial><origin xyz="0.06 0 0"/><mass value="7.0"/>
      <inertia ixx="0.0147875" ixy="0" ixz="0" iyy="0.0157937" iyz="0" izz="0.0157937"/></inertial>
  </link>
  <link name="wrist_yaw_link">
    <inertial><origin xyz="0.05 0 0"/><mass value="6.0"/>
      <inertia ixx="0.0108" ixy="0" ixz="0" iyy="0.0104" iyz="0" izz="0.0104"/></inertial>
  </link>
  <link name="gripper_base">
    <inertial><origin xyz="0.05 0 0"/><mass value="6.0"/>
      <inertia ixx="0.0147" ixy="0" ixz="0" iyy="0.01235" iyz="0" izz="0.01235"/></inertial>
  </link>
  <link name="jaw_upper">
    <inertial><origin xyz="0.06 0 0"/><mass value="1.8"/>
      <inertia ixx="0.0005625" ixy="0" ixz="0" iyy="0.00322125" iyz="0" izz="0.00322125"/></inertial>
  </link>
  <link name="jaw_upper_pad">
    <inertial><origin xyz="0.02 0 0"/><mass value="0.4"/>
      <inertia ixx="8e-05" ixy="0" ixz="0" iyy="0.000123333" iyz="0" izz="0.000123333"/></inertial>
  </link>
  <link name="jaw_lower">
    <inertial><origin xyz="0.06 0 0"/><mass value="1.8"/>
      <inertia ixx="0.0005625" ixy="0" ixz="0" iyy="0.00322125" iyz="0" izz="0.00322125"/></inertial>
  </link>
  <link name="wrist_camera">
    <inertial><origin xyz="0.03 0 0"/><mass value="1.2"/>
      <inertia ixx="0.0015" ixy="0" ixz="0" iyy="0.00219" iyz="0" izz="0.00219"/></inertial>
  </link>

  <joint name="slew" type="revolute">
    <parent link="base"/><child link="slew_link"/><origin xyz="0 0 0.08"/><axis xyz="0 0 1"/>
    <limit lower="-1.4" upper="1.4" effort="900" velocity="0.3"/>
  </joint>
  <joint name="shoulder" type="revolute">
    <parent link="slew_link"/><child link="upper_arm"/><origin xyz="0.16 0 0.06"/><axis xyz="0 1 0"/>
    <limit lower="-1.2" upper="1.6" effort="3000" velocity="0.3"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm"/><child link="forearm"/><origin xyz="0.72 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="0.2" effort="1800" velocity="0.3"/>
  </joint>
  <joint name="wrist_pitch" type="revolute">
    <parent link="forearm"/><child link="wrist_pitch_link"/><origin xyz="0.65 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.75" upper="1.75" effort="450" velocity="0.5"/>
  </joint>
  <joint name="wrist_yaw" type="revolute">
    <parent link="wrist_pitch_link"/><child link="wrist_yaw_link"/><origin xyz="0.12 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.75" upper="1.75" effort="350" velocity="0.5"/>
  </joint>
  <joint name="wrist_roll" type="continuous">
    <parent link="wrist_yaw_link"/><child link="gripper_base"/><origin xyz="0.10 0 0"/><axis xyz="1 0 0"/>
    <limit effort="120" velocity="1.0"/>
  </joint>

  <joint name="jaw_upper_joint" type="revolute">
    <parent link="gripper_base"/><child link="jaw_upper"/><origin xyz="0.10 0 -0.04"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.9" effort="250" velocity="0.5"/>
  </joint>
  <joint name="jaw_upper_pad_joint" type="fixed">
    <parent link="jaw_upper"/><child link="jaw_upper_pad"/><origin xyz="0.12 0 0"/>
  </joint>
  <joint name="jaw_lower_joint" type="revolute">
    <parent link="gripper_base"/><child link="jaw_lower"/><origin xyz="0.10 0 0.04"/><axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.9" effort="250" velocity="0.5"/>
  </joint>
  <joint name="camera_joint" type="fixed">
    <parent link="gripper_base"/><child link="wrist_camera"/><origin xyz="0.0 0.09 0" rpy="0 0 0.3"/>
  </joint>
</robot>
