# Section V's mission in one run, every mode change by gesture: lean to drive the robot 3 m to the
# closet (Locomotion), raise the right arm and open the door by its handle (Manipulation, as in
# door_opening), lower the arms and lean to move to a spot from which both the drill on the shelf
# and the wall on the left are within reach (Locomotion), raise the arm again, take the drill and
# pierce the wall three times (Manipulation, as in wall_drilling).
scene: full_mission
controller: coupled
duration: 150.0
seed: 0
planner_scale: 2.0
# N m/rad: the handle turns the hand about the vertical as the door opens; at 30 the wrist joint
# (12 N m) saturates resisting it.
rotational_stiffness: 15.0
phases: [approach, door_opening, reposition, drilling]
success:
  min: {door_angle_deg: 70, holes: 3}
  tasks_completed: true
tasks:
  # Locomotion to the closet.
  - DriveTo: {x: 1.5, y: 0.05, tolerance: 0.1}
  # 10 cm left of the handle, on the side away from the door's swing: the pull draws the
  # platform sideways, and it should not end up in the door's way.
  - DriveTo: {x: 2.87, y: 0.18, tolerance: 0.04}
  # Manipulation: the door.
  - EnterManipulation: {}
  - GraspFrame: {frame: "closet::closet_handle_grasp", approach: [-0.08, 0.0, 0.0]}
  - PullDoor: {joint: closet_door_hinge, frame: "closet::closet_handle_grasp", angle_deg: 75, speed: 0.08, co_contraction: 0.5}
  - OpenHand: {}
  - Wait: {duration: 1.0}
  - ExitManipulation: {}
  # Locomotion to the drilling spot, in front of the closet's opening. The pull has drawn the robot
  # beside the open door, on its outer side, with the hand next to its face: back off until the
  # hand (0.5 m ahead of the base) is clear of the door's free edge, go round it, then ahead.
  - DriveTo: {x: 2.05, y: -0.45, tolerance: 0.08}
  - DriveTo: {x: 2.05, y: 0.05, tolerance: 0.08}
  - DriveTo: {x: 3.1, y: 0.0, tolerance: 0.05}
  # Manipulation: the drill and the wall.
  - EnterManipulation: {}
  - GraspFrame: {frame: "drill::drill_grasp", approach: [-0.10, 0.0, 0.03]}
  - ReachFrame: {frame: "drill::drill_grasp", offset: [0.0, 0.0, 0.05], co_contraction: 0.3}
  - Wait: {duration: 1.5}
  - ReachFrame: {frame: "drill::drill_grasp", offset: [-0.35, 0.0, 0.05], co_contraction: 0.3}
  # The hand moves the target 3 cm beyond the wall's surface while co-contracting: with the
  # stiffness it sets along the wall's normal (about 1000 N/m) a thrust of some 20 N.
  - DrillHoles: {target: "wall::drill_target", points: [[0.0, 0.0], [0.08, 0.0], [-0.08, 0.0]],
                 standoff: 0.04, depth: 0.03, duration: 3.0, co_contraction: 0.7}
  - ReachFrame: {frame: "drill::drill_grasp", offset: [-0.45, 0.35, 0.0], co_contraction: 0.2}
