<?xml version="1.0"?>
<!-- Franka Emika Panda (FER) arm for MOCA-Drake. See models/README.md for every number's source.
  Kinematics: Franka's modified-DH table; joint frames coincide with franka_description's URDF.
  Inertials: Gaz et al., RA-L 2019 (identified; as in franka_description inertial.yaml), except the
  link-1 parameters a fixed-base identification cannot see (c_z, Ixx, Iyy, Ixz, Iyz): see README.
  Limits: Franka control-parameters table (position, velocity, effort).
  Drives: gear ratio and rotor inertia as Drake's franka_description panda_arm.urdf, chosen so that
  rotor_inertia x gear_ratio^2 is Franka's reflected inertia of each FR3 axis (its README): 0.6057,
  0.6057, 0.4625, 0.4625, 0.2055, 0.2055, 0.2055 kg m^2 (MocaPlantConfig.reflected_inertia).
  Geometry: capsules sized like the real links. -->
<robot name="panda">
  <material name="panda_white"><color rgba="0.93 0.93 0.93 1"/></material>
  <material name="panda_grey"><color rgba="0.30 0.30 0.32 1"/></material>
  <link name="panda_link0">
    <inertial><origin xyz="-0.041018 -0.00014 0.049974" rpy="0 0 0"/><mass value="0.629769"/><inertia ixx="0.00315" ixy="8.2904e-07" ixz="0.00015" iyy="0.00388" iyz="8.2299e-06" izz="0.004285"/></inertial>
    <visual name="base"><origin xyz="-0.0250 0.0000 0.0650" rpy="0.0000 0.6202 0.0000"/><geometry><capsule radius="0.07" length="0.0860"/></geometry><material name="panda_white"/></visual>
    <collision name="base"><origin xyz="-0.0250 0.0000 0.0650" rpy="0.0000 0.6202 0.0000"/><geometry><capsule radius="0.07" length="0.0860"/></geometry></collision>
  </link>
  <joint name="panda_joint1" type="revolute">
    <parent link="panda_link0"/><child link="panda_link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.175" effort="87"/>
  </joint>
  <link name="panda_link1">
    <inertial><origin xyz="0.003875 0.002081 -0.04762" rpy="0 0 0"/><mass value="4.970684"/><inertia ixx="0.03265" ixy="-0.000139" ixz="0.0" iyy="0.02884" iyz="0.0" izz="0.009117"/></inertial>
    <visual name="column"><origin xyz="0.0000 0.0000 -0.1250" rpy="0.0000 -0.0000 -1.5708"/><geometry><capsule radius="0.065" length="0.1300"/></geometry><material name="panda_white"/></visual>
    <collision name="column"><origin xyz="0.0000 0.0000 -0.1250" rpy="0.0000 -0.0000 -1.5708"/><geometry><capsule radius="0.065" length="0.1300"/></geometry></collision>
    <visual name="joint2_housing"><origin xyz="0.0000 0.0000 0.0000" rpy="-0.7854 -1.5708 -0.7854"/><geometry><capsule radius="0.062" length="0.0800"/></geometry><material name="panda_grey"/></visual>
    <collision name="joint2_housing"><origin xyz="0.0000 0.0000 0.0000" rpy="-0.7854 -1.5708 -0.7854"/><geometry><capsule radius="0.062" length="0.0800"/></geometry></collision>
  </link>
  <joint name="panda_joint2" type="revolute">
    <parent link="panda_link1"/><child link="panda_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" velocity="2.175" effort="87"/>
  </joint>
  <link name="panda_link2">
    <inertial><origin xyz="-0.003141 -0.02872 0.003495" rpy="0 0 0"/><mass value="0.646926"/><inertia ixx="0.007962" ixy="-0.003925" ixz="0.010254" iyy="0.02811" iyz="0.000704" izz="0.025995"/></inertial>
    <visual name="upper_arm"><origin xyz="0.0000 -0.1200 0.0000" rpy="0.7854 1.5708 -0.7854"/><geometry><capsule radius="0.06" length="0.1600"/></geometry><material name="panda_white"/></visual>
    <collision name="upper_arm"><origin xyz="0.0000 -0.1200 0.0000" rpy="0.7854 1.5708 -0.7854"/><geometry><capsule radius="0.06" length="0.1600"/></geometry></collision>
    <visual name="joint2_cover"><origin xyz="0.0000 0.0000 0.0000" rpy="0.0000 -0.0000 -1.5708"/><geometry><capsule radius="0.062" length="0.0800"/></geometry><material name="panda_grey"/></visual>
    <collision name="joint2_cover"><origin xyz="0.0000 0.0000 0.0000" rpy="0.0000 -0.0000 -1.5708"/><geometry><capsule radius="0.062" length="0.0800"/></geometry></collision>
  </link>
  <joint name="panda_joint3" type="revolute">
    <parent link="panda_link2"/><child link="panda_link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.175" effort="87"/>
  </joint>
  <link name="panda_link3">
    <inertial><origin xyz="0.027518 0.039252 -0.066502" rpy="0 0 0"/><mass value="3.228604"/><inertia ixx="0.037242" ixy="-0.004761" ixz="-0.011396" iyy="0.036155" iyz="-0.012805" izz="0.01083"/></inertial>
    <visual name="column"><origin xyz="0.0000 0.0000 -0.1050" rpy="0.0000 -0.0000 -1.5708"/><geometry><capsule radius="0.06" length="0.1100"/></geometry><material name="panda_white"/></visual>
    <collision name="column"><origin xyz="0.0000 0.0000 -0.1050" rpy="0.0000 -0.0000 -1.5708"/><geometry><capsule radius="0.06" length="0.1100"/></geometry></collision>
    <visual name="joint4_housing"><origin xyz="0.0825 0.0000 0.0000" rpy="-0.7854 -1.5708 -0.7854"/><geometry><capsule radius="0.058" length="0.0800"/></geometry><material name="panda_grey"/></visual>
    <collision name="joint4_housing"><origin xyz="0.0825 0.0000 0.0000" rpy="-0.7854 -1.5708 -0.7854"/><geometry><capsule radius="0.058" length="0.0800"/></geometry></collision>
  </link>
  <joint name="panda_joint4" type="revolute">
    <parent link="panda_link3"/><child link="panda_link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" velocity="2.175" effort="87"/>
  </joint>
  <link name="panda_link4">
    <inertial><origin xyz="-0.05317 0.104419 0.027454" rpy="0 0 0"/><mass value="3.587895"/><inertia ixx="0.025853" ixy="0.007796" ixz="-0.001332" iyy="0.019552" iyz="0.008641" izz="0.028323"/></inertial>
    <visual name="elbow"><origin xyz="0.0000 0.0000 0.0000" rpy="0.0000 -0.0000 -1.5708"/><geometry><capsule radius="0.058" length="0.0800"/></geometry><material name="panda_grey"/></visual>
    <collision name="elbow"><origin xyz="0.0000 0.0000 0.0000" rpy="0.0000 -0.0000 -1.5708"/><geometry><capsule radius="0.058" length="0.0800"/></geometry></collision>
    <visual name="elbow_link"><origin xyz="-0.0513 0.0900 0.0000" rpy="1.5708 -0.0000 -2.4784"/><geometry><capsule radius="0.055" length="0.1015"/></geometry><material name="panda_white"/></visual>
    <collision name="elbow_link"><origin xyz="-0.0513 0.0900 0.0000" rpy="1.5708 -0.0000 -2.4784"/><geometry><capsule radius="0.055" length="0.1015"/></geometry></collision>
  </link>
  <joint name="panda_joint5" type="revolute">
    <parent link="panda_link4"/><child link="panda_link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.61" effort="12"/>
  </joint>
  <link name="panda_link5">
    <inertial><origin xyz="-0.011953 0.041065 -0.038437" rpy="0 0 0"/><mass value="1.225946"/><inertia ixx="0.035549" ixy="-0.002117" ixz="-0.004037" iyy="0.029474" iyz="0.000229" izz="0.008627"/></inertial>
    <visual name="forearm"><origin xyz="0.0000 0.0250 -0.1900" rpy="0.0000 -0.0454 -1.5708"/><geometry><capsule radius="0.05" length="0.2202"/></geometry><material name="panda_white"/></visual>
    <collision name="forearm"><origin xyz="0.0000 0.0250 -0.1900" rpy="0.0000 -0.0454 -1.5708"/><geometry><capsule radius="0.05" length="0.2202"/></geometry></collision>
    <visual name="joint5_housing"><origin xyz="0.0000 0.0000 -0.0050" rpy="0.0000 -0.0000 -1.5708"/><geometry><capsule radius="0.055" length="0.0700"/></geometry><material name="panda_grey"/></visual>
    <collision name="joint5_housing"><origin xyz="0.0000 0.0000 -0.0050" rpy="0.0000 -0.0000 -1.5708"/><geometry><capsule radius="0.055" length="0.0700"/></geometry></collision>
  </link>
  <joint name="panda_joint6" type="revolute">
    <parent link="panda_link5"/><child link="panda_link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" velocity="2.61" effort="12"/>
  </joint>
  <link name="panda_link6">
    <inertial><origin xyz="0.060149 -0.014117 -0.010517" rpy="0 0 0"/><mass value="1.666555"/><inertia ixx="0.001964" ixy="0.000109" ixz="-0.001158" iyy="0.004354" iyz="0.000341" izz="0.005433"/></inertial>
    <visual name="wrist_housing"><origin xyz="0.0000 0.0000 -0.0050" rpy="0.0000 -0.0000 -1.5708"/><geometry><capsule radius="0.052" length="0.0700"/></geometry><material name="panda_grey"/></visual>
    <collision name="wrist_housing"><origin xyz="0.0000 0.0000 -0.0050" rpy="0.0000 -0.0000 -1.5708"/><geometry><capsule radius="0.052" length="0.0700"/></geometry></collision>
    <visual name="wrist_link"><origin xyz="0.0540 0.0000 0.0000" rpy="0.0000 1.5708 0.0000"/><geometry><capsule radius="0.045" length="0.0680"/></geometry><material name="panda_white"/></visual>
    <collision name="wrist_link"><origin xyz="0.0540 0.0000 0.0000" rpy="0.0000 1.5708 0.0000"/><geometry><capsule radius="0.045" length="0.0680"/></geometry></collision>
  </link>
  <joint name="panda_joint7" type="revolute">
    <parent link="panda_link6"/><child link="panda_link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.61" effort="12"/>
  </joint>
  <link name="panda_link7">
    <inertial><origin xyz="0.010517 -0.004252 0.061597" rpy="0 0 0"/><mass value="0.735522"/><inertia ixx="0.012516" ixy="-0.000428" ixz="-0.001196" iyy="0.010027" iyz="-0.000741" izz="0.004815"/></inertial>
    <visual name="flange_body"><origin xyz="0.0000 0.0000 0.0200" rpy="0.0000 -0.0000 -1.5708"/><geometry><capsule radius="0.045" length="0.1000"/></geometry><material name="panda_white"/></visual>
    <collision name="flange_body"><origin xyz="0.0000 0.0000 0.0200" rpy="0.0000 -0.0000 -1.5708"/><geometry><capsule radius="0.045" length="0.1000"/></geometry></collision>
  </link>
  <link name="panda_link8"/>
  <joint name="panda_joint8" type="fixed"><parent link="panda_link7"/><child link="panda_link8"/><origin xyz="0 0 0.107" rpy="0 0 0"/></joint>
  <transmission name="panda_tran1"><type>transmission_interface/SimpleTransmission</type><joint name="panda_joint1"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="panda_motor1"><drake:gear_ratio value="100.0"/><drake:rotor_inertia value="0.0000605721456"/></actuator></transmission>
  <transmission name="panda_tran2"><type>transmission_interface/SimpleTransmission</type><joint name="panda_joint2"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="panda_motor2"><drake:gear_ratio value="100.0"/><drake:rotor_inertia value="0.0000605721456"/></actuator></transmission>
  <transmission name="panda_tran3"><type>transmission_interface/SimpleTransmission</type><joint name="panda_joint3"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="panda_motor3"><drake:gear_ratio value="100.0"/><drake:rotor_inertia value="0.0000462474144"/></actuator></transmission>
  <transmission name="panda_tran4"><type>transmission_interface/SimpleTransmission</type><joint name="panda_joint4"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="panda_motor4"><drake:gear_ratio value="100.0"/><drake:rotor_inertia value="0.0000462474144"/></actuator></transmission>
  <transmission name="panda_tran5"><type>transmission_interface/SimpleTransmission</type><joint name="panda_joint5"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="panda_motor5"><drake:gear_ratio value="100.0"/><drake:rotor_inertia value="0.0000205544064"/></actuator></transmission>
  <transmission name="panda_tran6"><type>transmission_interface/SimpleTransmission</type><joint name="panda_joint6"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="panda_motor6"><drake:gear_ratio value="100.0"/><drake:rotor_inertia value="0.0000205544064"/></actuator></transmission>
  <transmission name="panda_tran7"><type>transmission_interface/SimpleTransmission</type><joint name="panda_joint7"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="panda_motor7"><drake:gear_ratio value="100.0"/><drake:rotor_inertia value="0.0000205544064"/></actuator></transmission>
</robot>
