# Drive the navigation course by leaning: through the gap between the first two obstacles to a
# point 3 m ahead, then stand still (the base must stay put while the operator sways in the
# dead-zone).
scene: navigation
controller: coupled
duration: 45.0
seed: 0
goal: [3.0, 0.0]
success:
  max: {goal_distance_m: 0.12}
  tasks_completed: true
tasks:
  - DriveTo: {x: 1.2, y: 0.0, tolerance: 0.08}
  - DriveTo: {x: 3.0, y: 0.0, tolerance: 0.08}
  - Wait: {duration: 2.0}
