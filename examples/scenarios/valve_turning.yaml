# The valve turning task of Section V: the valve stands ahead of the robot, its hand wheel
# horizontal. The operator leans to bring the robot close enough for their reach (the knob's
# circle runs 12 cm beyond the wheel's axis), switches to Manipulation, takes the wheel's knob from above and turns
# the wheel a quarter turn against its 2 N m of friction by sweeping the hand along the knob's
# circle, then lets go. The point grasp lets the hand keep its orientation while the knob turns.
scene: valve_turning
controller: coupled
duration: 45.0
seed: 0
planner_scale: 1.5
success:
  min: {valve_angle_deg: 80}
tasks:
  - DriveTo: {x: 0.15, y: 0.0, tolerance: 0.04}
  - EnterManipulation: {}
  - GraspFrame: {frame: "valve::valve_handle_grasp", approach: [0.0, 0.0, 0.06]}
  - TurnJoint: {joint: valve_joint, frame: "valve::valve_handle_grasp", angle_deg: 90, speed: 0.05, co_contraction: 0.5}
  - OpenHand: {}
  - ReachFrame: {frame: "valve::valve_handle_grasp", offset: [0.0, -0.12, 0.10]}
