# MOCA: SUMMIT-XL STEEL base, Franka Panda arm on the base's riser, Pisa/IIT SoftHand on the flange.
# The base's odometry frame is welded to the world; base_x, base_y, base_yaw move the chassis.
# Scenes include this file and set the base's start pose with default_joint_positions on summit_xl.
directives:
- add_model:
    name: summit_xl
    file: package://moca_models/moca/summit_xl_steel.urdf
- add_weld:
    parent: world
    child: summit_xl::summit_odom
- add_model:
    name: panda
    file: package://moca_models/moca/panda_arm.urdf
    default_joint_positions:
      # q_ready, Franka's "move to start" posture.
      panda_joint1: [0.0]
      panda_joint2: [-0.7853981633974483]
      panda_joint3: [0.0]
      panda_joint4: [-2.356194490192345]
      panda_joint5: [0.0]
      panda_joint6: [1.5707963267948966]
      panda_joint7: [0.7853981633974483]
- add_weld:
    parent: summit_xl::arm_mount
    child: panda::panda_link0
- add_model:
    name: softhand
    file: package://moca_models/moca/softhand.urdf
- add_weld:
    # Like the Franka Hand, the hand is turned -45 degrees about the flange z axis, so that at
    # q_ready its palm faces the base's forward (+x) direction.
    parent: panda::panda_link8
    child: softhand::softhand_palm
    X_PC:
      rotation: !Rpy { deg: [0.0, 0.0, -45.0] }
