# Fig. 5(b): the closet ahead with its door open, the 2 kg drill on its shelf with the bit pointing
# left, the wall on the left. The operator leans to bring the robot to a spot from which both the
# drill and the wall are within reach, switches to Manipulation, reaches into the closet, takes the
# drill from above, lifts it, holds it still (the
# robot feels its weight), draws it out of the closet and pierces the wall three times, pressing
# with co-contraction, at the target and 8 cm either side of it.
scene: wall_drilling
controller: coupled
duration: 90.0
seed: 0
planner_scale: 1.5
success:
  min: {holes: 3}
  tasks_completed: true
tasks:
  - DriveTo: {x: 0.25, y: 0.0, tolerance: 0.05}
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
