<?xml version="1.0"?>
<!-- A made-up 6-joint arm with a gripper for the tests (authored for uvms_gym; no real arm). Its first
     four joints are example_arm4.urdf's (the ARM 5E's geometry), then a wrist pitch and a tool roll.
     Off the base_link -> tcp path hang a cover on base_link, a camera on the forearm, a two-finger
     gripper on gripper_base (revolute fingers, one with a revolute tip, one a mimic) and a marker
     fixed below the tip tcp. grip6_arm_lumped.urdf is this arm with those merged by hand. -->
<robot name="grip6">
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
    <inertial><origin xyz="0 0 0.07"/><mass value="0.6"/>
      <inertia ixx="1.2e-3" ixy="0" ixz="0" iyy="1.2e-3" iyz="0" izz="3e-4"/></inertial>
  </link>
  <link name="wrist_pitch_link">
    <inertial><origin xyz="0 0 0.05"/><mass value="0.4"/>
      <inertia ixx="4e-4" ixy="0" ixz="0" iyy="4e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="link6">
    <inertial><origin xyz="0 0 0.02"/><mass value="0.3"/>
      <inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="5e-5"/></inertial>
  </link>
  <link name="gripper_base">
    <inertial><origin xyz="0 0 0.01"/><mass value="0.4"/>
      <inertia ixx="2e-4" ixy="0" ixz="0" iyy="2e-4" iyz="0" izz="3e-4"/></inertial>
    <visual><geometry><mesh filename="package://grip6/meshes/gripper.stl"/></geometry></visual>
  </link>
  <link name="tcp"/>
  <link name="base_cover">
    <inertial><origin xyz="0.01 0 0"/><mass value="0.2"/>
      <inertia ixx="1e-4" ixy="1e-5" ixz="0" iyy="2e-4" iyz="0" izz="2e-4"/></inertial>
  </link>
  <link name="camera">
    <inertial><origin xyz="0.01 0 0.005"/><mass value="0.25"/>
      <inertia ixx="1e-4" ixy="0" ixz="1e-5" iyy="1.2e-4" iyz="0" izz="1.5e-4"/></inertial>
  </link>
  <link name="finger_left">
    <inertial><origin xyz="0 0 0.04"/><mass value="0.3"/>
      <inertia ixx="2e-4" ixy="0" ixz="1e-5" iyy="2e-4" iyz="0" izz="4e-5"/></inertial>
  </link>
  <link name="finger_left_tip">
    <inertial><origin xyz="0 0 0.015"/><mass value="0.1"/>
      <inertia ixx="2e-5" ixy="0" ixz="0" iyy="2e-5" iyz="0" izz="5e-6"/></inertial>
  </link>
  <link name="finger_right">
    <inertial><origin xyz="0 0 0.04"/><mass value="0.3"/>
      <inertia ixx="2e-4" ixy="0" ixz="0" iyy="2e-4" iyz="0" izz="4e-5"/></inertial>
  </link>
  <link name="tcp_marker">
    <inertial><mass value="0.05"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
  </link>

  <joint name="slew" type="revolute">
    <parent link="base_link"/><child link="slew_link"/><origin xyz="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-0.52" upper="1.46" effort="30" velocity="1"/>
  </joint>
  <joint name="elevation" type="revolute">
    <parent link="slew_link"/><child link="upper_arm"/><origin xyz="0.1 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-0.1471" upper="1.314" effort="70" velocity="1"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm"/><child link="forearm"/><origin xyz="0.26 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.297" upper="0.73" effort="40" velocity="1"/>
  </joint>
  <joint name="wrist_roll" type="revolute">
    <parent link="forearm"/><child link="wrist"/><origin xyz="0.09 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-3.14" upper="3.14" effort="10" velocity="1"/>
  </joint>
  <joint name="wrist_pitch" type="revolute">
    <parent link="wrist"/><child link="wrist_pitch_link"/><origin xyz="0 0 0.15"/><axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="1.5" effort="10" velocity="1"/>
  </joint>
  <joint name="tool_roll" type="revolute">
    <parent link="wrist_pitch_link"/><child link="link6"/><origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-3.1" upper="3.1" effort="6" velocity="1"/>
  </joint>
  <joint name="gripper_mount" type="fixed">
    <parent link="link6"/><child link="gripper_base"/><origin xyz="0 0 0.03"/>
  </joint>
  <joint name="tcp_joint" type="fixed">
    <parent link="gripper_base"/><child link="tcp"/><origin xyz="0 0 0.01"/>
  </joint>
  <joint name="cover_joint" type="fixed">
    <parent link="base_link"/><child link="base_cover"/><origin xyz="-0.03 0.02 -0.05" rpy="0 0 0.3"/>
  </joint>
  <joint name="camera_joint" type="fixed">
    <parent link="forearm"/><child link="camera"/><origin xyz="0.04 0.05 0.02" rpy="0.2 -0.1 0.4"/>
  </joint>
  <joint name="finger_left_joint" type="revolute">
    <parent link="gripper_base"/><child link="finger_left"/><origin xyz="0.03 0 0.02" rpy="0 -0.3 0"/>
    <axis xyz="0 1 0"/><limit lower="0" upper="0.8" effort="5" velocity="1"/>
  </joint>
  <joint name="finger_left_tip_joint" type="revolute">
    <parent link="finger_left"/><child link="finger_left_tip"/><origin xyz="0 0 0.08" rpy="0 0.5 0"/>
    <axis xyz="0 1 0"/><limit lower="-0.5" upper="0.5" effort="2" velocity="1"/>
  </joint>
  <joint name="finger_right_joint" type="revolute">
    <parent link="gripper_base"/><child link="finger_right"/><origin xyz="-0.03 0 0.02" rpy="0 0.3 3.14159"/>
    <axis xyz="0 1 0"/><limit lower="0" upper="0.8" effort="5" velocity="1"/><mimic joint="finger_left_joint"/>
  </joint>
  <joint name="marker_joint" type="fixed">
    <parent link="tcp"/><child link="tcp_marker"/><origin xyz="0 0.01 0.005"/>
  </joint>
</robot>
