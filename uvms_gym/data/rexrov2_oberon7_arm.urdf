<?xml version="1.0"?>
<!-- The Oberon 7 hydraulic arm of UUV Simulator's RexROV 2 (6 revolute joints, a parallel gripper),
     re-authored for uvms_gym from the public numbers of
       [O] github.com/uuvsimulator/uuv_manipulators (Apache-2.0), commit 1c73752f80ee0c4517bff8cb31316c12692775a0:
           oberon7/oberon7_description/urdf/serial_arm.xacro (joint origins, axes, limits, efforts),
           urdf/parallel_gripper.xacro (gripper joints), urdf/parameters/serial_arm.xacro and
           urdf/parameters/parallel_gripper.xacro (bounding boxes, centres of mass, total mass 54 kg).
     Masses and inertias follow [O]'s own rules, evaluated here: an arm link's mass is
     54 kg x its bounding-box volume / the sum of all bounding boxes (0.0485455 m^3), a gripper link's
     54 kg x its box / 0.015564 m^3; the inertia is the solid box of that mass about the CoM
     (ixx = m (w^2 + h^2) / 12, iyy = m (l^2 + h^2) / 12, izz = m (w^2 + l^2) / 12). They equal
     [O]'s generated oberon7_description/models/oberon7/model.urdf to its printed digits.
     Link names drop [O]'s namespace prefix. The finger-tip joints of [O] are revolute with
     lower = upper = 0 (immobile); they are written here as fixed joints.
     The gripper (finger_left/right and their tips) is a side branch of end_effector, the arm's tip:
     uvms_gym lumps it into the tip body at its zero (closed) opening.
     No meshes, visuals or collisions: uvms_gym reads joints and inertials only. -->
<robot name="oberon7">
  <link name="base">
    <inertial><origin xyz="-0.101581 -0.001371 -0.009781"/><mass value="9.674677170"/>
      <inertia ixx="0.05117316781" ixy="0" ixz="0" iyy="0.08367717241" iyz="0" izz="0.09580329782"/></inertial>
  </link>
  <link name="shoulder_link">
    <inertial><origin xyz="0.039670 0.005441 0.017383"/><mass value="6.722252469"/>
      <inertia ixx="0.04258397383" ixy="0" ixz="0" iyy="0.05132575486" iyz="0" izz="0.02957654138"/></inertial>
  </link>
  <link name="upper_arm">
    <inertial><origin xyz="0.312501 0.017478 -0.000002"/><mass value="12.44439991"/>
      <inertia ixx="0.03782344832" ixy="0" ixz="0" iyy="0.4114881805" iyz="0" izz="0.4154208546"/></inertial>
  </link>
  <link name="elbow_link">
    <inertial><origin xyz="0.125269 -0.074675 0.0"/><mass value="10.31450887"/>
      <inertia ixx="0.07171978737" ixy="0" ixz="0" iyy="0.07240908344" iyz="0" izz="0.1027617503"/></inertial>
  </link>
  <link name="forearm">
    <inertial><origin xyz="0 0 0.15797880314911714"/><mass value="8.546261756"/>
      <inertia ixx="0.09617944208" ixy="0" ixz="0" iyy="0.09619023031" iyz="0" izz="0.03268402567"/></inertial>
  </link>
  <link name="wrist_link">
    <inertial><origin xyz="0.104016 0.003308 -0.000027"/><mass value="3.902423578"/>
      <inertia ixx="0.01042822094" ixy="0" ixz="0" iyy="0.02115366366" iyz="0" izz="0.02052672198"/></inertial>
  </link>
  <link name="end_effector">
    <inertial><origin xyz="0.024426 0 -0.000014"/><mass value="3.461145811"/>
      <inertia ixx="0.007745217407" ixy="0" ixz="0" iyy="0.005361426485" iyz="0" izz="0.005570556853"/></inertial>
  </link>
  <link name="finger_left">
    <inertial><origin xyz="0.025268 -0.001931 -0.000079"/><mass value="0.8797705118"/>
      <inertia ixx="0.0003783306058" ixy="0" ixz="0" iyy="0.0008861483302" iyz="0" izz="0.0009192308043"/></inertial>
  </link>
  <link name="finger_tip_left">
    <inertial><origin xyz="0.027744 0.017278 0.0"/><mass value="1.125505241"/>
      <inertia ixx="0.0006110470018" ixy="0" ixz="0" iyy="0.00134903081" iyz="0" izz="0.001215556099"/></inertial>
  </link>
  <link name="finger_right">
    <inertial><origin xyz="0.025268 -0.001931 -0.000079"/><mass value="0.8797705118"/>
      <inertia ixx="0.0003783306058" ixy="0" ixz="0" iyy="0.0008861483302" iyz="0" izz="0.0009192308043"/></inertial>
  </link>
  <link name="finger_tip_right">
    <inertial><origin xyz="0.027744 0.017278 0.0"/><mass value="1.125505241"/>
      <inertia ixx="0.0006110470018" ixy="0" ixz="0" iyy="0.00134903081" iyz="0" izz="0.001215556099"/></inertial>
  </link>

  <!-- Joint limits: [O]'s degrees (60, 90, -90/60, 135, 90, 2 pi) in radians; efforts in N m. -->
  <joint name="azimuth" type="revolute">
    <parent link="base"/><child link="shoulder_link"/><axis xyz="0 0 1"/>
    <limit lower="-1.0471975511965976" upper="1.0471975511965976" effort="200" velocity="0.17"/>
  </joint>
  <joint name="shoulder" type="revolute">
    <parent link="shoulder_link"/><child link="upper_arm"/>
    <origin xyz="0.06955 0.00015 0.01536" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" effort="5000" velocity="0.17"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm"/><child link="elbow_link"/>
    <origin xyz="0.55616 -0.01229 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.5707963267948966" upper="1.0471975511965976" effort="300" velocity="0.15"/>
  </joint>
  <joint name="roll" type="revolute">
    <parent link="elbow_link"/><child link="forearm"/>
    <origin xyz="0.1349014 -0.1936267 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.356194490192345" upper="2.356194490192345" effort="1000" velocity="0.25"/>
  </joint>
  <joint name="pitch" type="revolute">
    <parent link="forearm"/><child link="wrist_link"/>
    <origin xyz="0 0 0.31595760629823427" rpy="-1.5707963267948966 -1.5707963267948966 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" effort="50" velocity="0.3"/>
  </joint>
  <joint name="wrist" type="revolute">
    <parent link="wrist_link"/><child link="end_effector"/>
    <origin xyz="0.19304 0 0" rpy="-1.5707963267948966 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="10" velocity="0.15"/>
  </joint>

  <!-- The gripper: two fingers hinged on end_effector (effort 30 N m, opening 0 .. 0.3333 pi). -->
  <joint name="finger_left_joint" type="revolute">
    <parent link="end_effector"/><child link="finger_left"/>
    <origin xyz="0.0444267 0.0391376 0"/><axis xyz="0 0 1"/>
    <limit lower="0" upper="1.0470928314" effort="30" velocity="0.15"/>
  </joint>
  <joint name="finger_tip_left_joint" type="fixed">
    <parent link="finger_left"/><child link="finger_tip_left"/>
    <origin xyz="0.06431 0 0" rpy="3.141592653589793 0 0"/>
  </joint>
  <joint name="finger_right_joint" type="revolute">
    <parent link="end_effector"/><child link="finger_right"/>
    <origin xyz="0.0444267 -0.0391376 0" rpy="3.141592653589793 3.141592653589793 3.141592653589793"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0" upper="1.0470928314" effort="30" velocity="0.15"/>
  </joint>
  <joint name="finger_tip_right_joint" type="fixed">
    <parent link="finger_right"/><child link="finger_tip_right"/>
    <origin xyz="0.06431 0 0"/>
  </joint>
</robot>
