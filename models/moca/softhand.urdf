<?xml version="1.0"?>
<!-- Pisa/IIT SoftHand stand-in for MOCA-Drake (see models/README.md).
  One actuator drives one synergy coordinate (softhand_synergy_joint, 0 = open, 1.4 rad = closed):
  the first postural synergy, which closes all fingers together as the real hand's single tendon
  does. The four fingers flex as one link on the synergy joint; the thumb follows it at 0.8 times
  its angle and closes across the palm. The tendon's coupling is a stiff servo of the thumb joint on
  0.8 times the synergy joint's angle (moca_drake.plant, "softhand_servo"), not a <mimic> coupler:
  the plant's step is then free of constraints on the hand. Total mass 0.48 kg
  (the commercial qb SoftHand weighs 0.48 kg). The fingers are visual only: grasping is done by
  the grasp weld (moca_drake.grasp), the stand-in for the adaptive soft grasp.
  softhand_grasp is where a grasped handle's axis sits: along y, 4 cm in front of the palm. -->
<robot name="softhand">
  <material name="hand_black"><color rgba="0.10 0.10 0.11 1"/></material>
  <material name="hand_skin"><color rgba="0.20 0.20 0.22 1"/></material>
  <link name="softhand_palm">
    <inertial><origin xyz="0 0 0.07"/><mass value="0.40"/>
      <inertia ixx="5.6e-4" ixy="0" ixz="0" iyy="4.2e-4" iyz="0" izz="3.1e-4"/></inertial>
    <visual name="wrist_adapter"><origin xyz="0 0 0.015"/><geometry><cylinder radius="0.04" length="0.03"/></geometry><material name="hand_black"/></visual>
    <visual name="palm"><origin xyz="0 0 0.08"/><geometry><box size="0.035 0.09 0.10"/></geometry><material name="hand_skin"/></visual>
    <collision name="wrist_adapter"><origin xyz="0 0 0.015"/><geometry><cylinder radius="0.04" length="0.03"/></geometry></collision>
    <collision name="palm"><origin xyz="0 0 0.08"/><geometry><box size="0.035 0.09 0.10"/></geometry></collision>
  </link>
  <link name="softhand_grasp"/>
  <joint name="softhand_grasp_frame" type="fixed">
    <parent link="softhand_palm"/><child link="softhand_grasp"/><origin xyz="0.04 0 0.10"/>
  </joint>
  <link name="softhand_fingers">
    <inertial><origin xyz="0 0 0.0390"/><mass value="0.06"/>
      <inertia ixx="6.177e-05" ixy="0" ixz="0" iyy="3.177e-05" iyz="0" izz="3.271e-05"/></inertial>
    <visual name="finger_0"><origin xyz="0 -0.03 0.0375"/><geometry><capsule radius="0.0095" length="0.0560"/></geometry><material name="hand_skin"/></visual>
    <visual name="finger_1"><origin xyz="0 -0.01 0.0400"/><geometry><capsule radius="0.0095" length="0.0610"/></geometry><material name="hand_skin"/></visual>
    <visual name="finger_2"><origin xyz="0 0.01 0.0375"/><geometry><capsule radius="0.0095" length="0.0560"/></geometry><material name="hand_skin"/></visual>
    <visual name="finger_3"><origin xyz="0 0.03 0.0325"/><geometry><capsule radius="0.0095" length="0.0460"/></geometry><material name="hand_skin"/></visual>
  </link>
  <joint name="softhand_synergy_joint" type="revolute">
    <!-- The knuckle line at the palm's top edge; positive angles flex the fingers towards +x. -->
    <parent link="softhand_palm"/><child link="softhand_fingers"/><origin xyz="0 0 0.13"/>
    <axis xyz="0 1 0"/><limit lower="0" upper="1.4" velocity="3.0" effort="2.0"/>
  </joint>
  <link name="softhand_thumb">
    <inertial><origin xyz="0 0.0300 0"/><mass value="0.02"/>
      <inertia ixx="6.551e-06" ixy="0" ixz="0" iyy="1.103e-06" iyz="0" izz="6.551e-06"/></inertial>
    <visual><origin xyz="0 0.0300 0" rpy="1.5707963267948966 0 0"/><geometry><capsule radius="0.0105" length="0.0390"/></geometry><material name="hand_skin"/></visual>
  </link>
  <joint name="softhand_thumb_joint" type="revolute">
    <!-- On the palm's +y side, pointing along +y; positive angles swing it across the palm front. -->
    <parent link="softhand_palm"/><child link="softhand_thumb"/>
    <origin xyz="0.012 0.045 0.055" rpy="0 0 0"/><axis xyz="0 0 -1"/>
    <limit lower="0" upper="1.120" velocity="3.0" effort="2.0"/>
  </joint>
  <transmission name="softhand_tran"><type>transmission_interface/SimpleTransmission</type>
    <joint name="softhand_synergy_joint"/><actuator name="softhand_synergy_motor"/></transmission>
  <!-- The tendon's pull on the thumb (see the header): driven by the servo on 0.8 x the synergy. -->
  <transmission name="softhand_thumb_tran"><type>transmission_interface/SimpleTransmission</type>
    <joint name="softhand_thumb_joint"/><actuator name="softhand_thumb_tendon"/></transmission>
</robot>
