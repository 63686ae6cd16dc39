<?xml version="1.0"?>
<!-- A made-up 6-joint arm with a gripper for the tests (authored for uvms_gym; no real arm). Its first
     four joints are example_arm4.urdf's (the ARM 5E's geometry), then a wrist pitch and a tool roll.
     This is grip6_arm.urdf with its side branches merged by hand into the links they hang from
     (mass, centre of mass, inertia about it by the parallel-axis theorem; every joint off the path
     at zero): base_cover into base_link, camera into forearm, the fingers into gripper_base, the
     marker into tcp. The numbers come from a standalone numpy script (not the package's code). -->
<robot name="grip6_lumped">
  <link name="base_link">
    <inertial><origin xyz="-0.005841895745355412 0.006558629161889542 -0.028571428571428577"/><mass value="0.7"/>
      <inertia ixx="0.0008069355519375732" ixy="4.707218112270628e-05" ixz="-8.762843618033117e-05" iyy="0.0008852081893751657" iyz="9.837943742834313e-05" izz="0.0011350008841698818"/></inertial>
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
    <inertial><origin xyz="0.04558583199844269 0.007538469400911414 0.0036963122574967663"/><mass value="1.75"/>
      <inertia ixx="0.0020431312184953877" ixy="-5.546398040617762e-05" ixz="-1.601557340915615e-05" iyy="0.0018768125798145567" iyz="-0.0002962614623438983" izz="0.0023635795329098115"/></inertial>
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
    <inertial><origin xyz="-0.005598766015416172 8.554793499556583e-09 0.0454916977443466"/><mass value="1.0999999999999999"/>
      <inertia ixx="0.0016175967471993781" ixy="3.779383111113331e-10" ixz="0.0001246105371870857" iyy="0.0022498602371637047" iyz="-2.395816102026447e-10" izz="0.0010172634899649525"/></inertial>
  </link>
  <link name="tcp">
    <inertial><origin xyz="0.0 0.01 0.005"/><mass value="0.05"/>
      <inertia ixx="1e-06" ixy="0.0" ixz="0.0" iyy="1e-06" iyz="0.0" izz="1e-06"/></inertial>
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
</robot>
