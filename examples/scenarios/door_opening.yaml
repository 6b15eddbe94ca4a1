# Fig. 5(a): drive up to the closet, switch to Manipulation, grasp the handle, pull the door open
# along its hinge's arc while co-contracting, let go. The planner maps hand motion 2:1 so that the
# handle's arc (0.9 m to 70 degrees) fits a person's reach. The operator does not turn the hand
# (their forearm cannot follow the handle's 70-degree turn): the hand holds the handle with a point
# grasp and rolls about it as the handle turns.
scene: door_opening
controller: coupled
duration: 60.0
seed: 0
planner_scale: 2.0
# N m/rad: the handle turns the hand about the vertical as the door opens; at 30 the wrist joint
# (12 N m) saturates resisting it.
rotational_stiffness: 15.0
success:
  min: {door_angle_deg: 70}
tasks:
  - DriveTo: {x: 0.12, y: 0.0, tolerance: 0.04}
  - EnterManipulation: {}
  - GraspFrame: {frame: "closet::closet_handle_grasp", approach: [-0.08, 0.0, 0.0]}
  - PullDoor: {joint: closet_door_hinge, frame: "closet::closet_handle_grasp", angle_deg: 75, speed: 0.08, co_contraction: 0.5}
  - OpenHand: {}
  - Wait: {duration: 1.0}
