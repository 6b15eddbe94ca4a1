<?xml version="1.0"?>
<!-- Robotnik SUMMIT-XL STEEL (omnidirectional) base for MOCA-Drake. Sources in models/README.md.
  Chassis mass/inertia and wheel layout, radius, width and mass: Robotnik summit_xl_common
  (summit_xl_steel_base.urdf.xacro, summit_xl_steel_omni.urdf.xacro, omni_wheel.urdf.xacro).
  Motion: x, y, yaw through three single-DoF joints (a planar joint that can carry actuators),
  each driven by a PD-controlled actuator, the stand-in for the robot's high-gain velocity interface
  (as Robotnik's own Gazebo model uses a planar-move plugin instead of simulating the rollers).
  The wheels are fixed to the chassis: they carry mass and look, they do not roll. -->
<robot name="summit_xl_steel">
  <material name="summit_black"><color rgba="0.12 0.12 0.13 1"/></material>
  <material name="summit_grey"><color rgba="0.45 0.46 0.48 1"/></material>
  <material name="summit_orange"><color rgba="0.93 0.45 0.10 1"/></material>
  <material name="aluminium"><color rgba="0.75 0.76 0.78 1"/></material>
  <link name="summit_odom"/>
  <link name="summit_x_link"/>
  <link name="summit_y_link"/>
  <joint name="base_x" type="prismatic">
    <parent link="summit_odom"/><child link="summit_x_link"/><axis xyz="1 0 0"/>
    <limit lower="-100" upper="100" velocity="3.0" effort="700"/>
  </joint>
  <joint name="base_y" type="prismatic">
    <parent link="summit_x_link"/><child link="summit_y_link"/><axis xyz="0 1 0"/>
    <limit lower="-100" upper="100" velocity="3.0" effort="700"/>
  </joint>
  <joint name="base_yaw" type="continuous">
    <parent link="summit_y_link"/><child link="base_link"/>
    <origin xyz="0 0 0.127" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit velocity="3.0" effort="250"/>
  </joint>
  <link name="base_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="25.0"/>
      <inertia ixx="1.391" ixy="0.004" ixz="0" iyy="6.853" iyz="0" izz="6.125"/></inertial>
    <visual name="chassis"><origin xyz="0 0 0.06"/><geometry><box size="0.72 0.30 0.20"/></geometry><material name="summit_black"/></visual>
    <visual name="deck"><origin xyz="0 0 0.19"/><geometry><box size="0.78 0.60 0.06"/></geometry><material name="summit_grey"/></visual>
    <visual name="front_bumper"><origin xyz="0.38 0 0.10"/><geometry><box size="0.04 0.50 0.10"/></geometry><material name="summit_orange"/></visual>
    <visual name="rear_bumper"><origin xyz="-0.38 0 0.10"/><geometry><box size="0.04 0.50 0.10"/></geometry><material name="summit_orange"/></visual>
    <collision name="chassis"><origin xyz="0 0 0.06"/><geometry><box size="0.72 0.30 0.20"/></geometry></collision>
    <collision name="deck"><origin xyz="0 0 0.19"/><geometry><box size="0.78 0.60 0.06"/></geometry></collision>
    <collision name="front_bumper"><origin xyz="0.38 0 0.10"/><geometry><box size="0.04 0.50 0.10"/></geometry></collision>
    <collision name="rear_bumper"><origin xyz="-0.38 0 0.10"/><geometry><box size="0.04 0.50 0.10"/></geometry></collision>
    <!-- Arm riser (aluminium mount) and camera pole: part of the chassis body. -->
    <visual name="arm_riser"><origin xyz="0.16 0 0.27"/><geometry><box size="0.24 0.24 0.10"/></geometry><material name="aluminium"/></visual>
    <collision name="arm_riser"><origin xyz="0.16 0 0.27"/><geometry><box size="0.24 0.24 0.10"/></geometry></collision>
    <visual name="camera_pole"><origin xyz="-0.28 0 0.70"/><geometry><cylinder radius="0.02" length="0.96"/></geometry><material name="aluminium"/></visual>
    <collision name="camera_pole"><origin xyz="-0.28 0 0.70"/><geometry><cylinder radius="0.02" length="0.96"/></geometry></collision>
    <visual name="camera"><origin xyz="-0.26 0 1.20"/><geometry><box size="0.05 0.12 0.04"/></geometry><material name="summit_black"/></visual>
  </link>
  <link name="front_left_wheel">
    <inertial><mass value="6.5"/><inertia ixx="0.03031" ixy="0" ixz="0" iyy="0.05242" iyz="0" izz="0.03031"/></inertial>
    <visual><origin rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.127" length="0.087"/></geometry><material name="summit_black"/></visual>
  </link>
  <joint name="front_left_wheel_mount" type="fixed">
    <parent link="base_link"/><child link="front_left_wheel"/><origin xyz="0.2225 0.205 0"/>
  </joint>
  <link name="front_right_wheel">
    <inertial><mass value="6.5"/><inertia ixx="0.03031" ixy="0" ixz="0" iyy="0.05242" iyz="0" izz="0.03031"/></inertial>
    <visual><origin rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.127" length="0.087"/></geometry><material name="summit_black"/></visual>
  </link>
  <joint name="front_right_wheel_mount" type="fixed">
    <parent link="base_link"/><child link="front_right_wheel"/><origin xyz="0.2225 -0.205 0"/>
  </joint>
  <link name="rear_left_wheel">
    <inertial><mass value="6.5"/><inertia ixx="0.03031" ixy="0" ixz="0" iyy="0.05242" iyz="0" izz="0.03031"/></inertial>
    <visual><origin rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.127" length="0.087"/></geometry><material name="summit_black"/></visual>
  </link>
  <joint name="rear_left_wheel_mount" type="fixed">
    <parent link="base_link"/><child link="rear_left_wheel"/><origin xyz="-0.2225 0.205 0"/>
  </joint>
  <link name="rear_right_wheel">
    <inertial><mass value="6.5"/><inertia ixx="0.03031" ixy="0" ixz="0" iyy="0.05242" iyz="0" izz="0.03031"/></inertial>
    <visual><origin rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.127" length="0.087"/></geometry><material name="summit_black"/></visual>
  </link>
  <joint name="rear_right_wheel_mount" type="fixed">
    <parent link="base_link"/><child link="rear_right_wheel"/><origin xyz="-0.2225 -0.205 0"/>
  </joint>
  <!-- panda_link0 sits on the riser: 0.16 m ahead of the base centre, 0.32 m above base_link
       (0.447 m above the floor). -->
  <link name="arm_mount"/>
  <joint name="arm_mount_joint" type="fixed">
    <parent link="base_link"/><child link="arm_mount"/><origin xyz="0.16 0 0.32" rpy="0 0 0"/>
  </joint>
  <!-- Camera frame on the pole: z forward (optical axis), x right, y down, pitched 20 degrees down. -->
  <link name="camera_link"/>
  <joint name="camera_joint" type="fixed">
    <parent link="base_link"/><child link="camera_link"/>
    <origin xyz="-0.23 0 1.20" rpy="-1.9198621771937625 0 -1.5707963267948966"/>
  </joint>
  <transmission name="base_x_tran"><type>transmission_interface/SimpleTransmission</type><joint name="base_x"/><actuator name="base_x_motor"/></transmission>
  <transmission name="base_y_tran"><type>transmission_interface/SimpleTransmission</type><joint name="base_y"/><actuator name="base_y_motor"/></transmission>
  <transmission name="base_yaw_tran"><type>transmission_interface/SimpleTransmission</type><joint name="base_yaw"/><actuator name="base_yaw_motor"/></transmission>
</robot>
