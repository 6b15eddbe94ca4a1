# A short course: start at the origin facing +x, pass three box obstacles (a slalom),
# reach the goal frame 6 m ahead.
directives:
- add_directives:
    file: package://moca_models/moca.dmd.yaml
- add_model:
    name: floor
    file: package://moca_models/scene_objects/floor.sdf
- add_weld:
    parent: world
    child: floor::floor_body
- add_model:
    name: obstacle_1
    file: package://moca_models/scene_objects/obstacle.sdf
- add_weld:
    parent: world
    child: obstacle_1::obstacle_body
    X_PC:
      translation: [2.0, 0.7, 0.0]
- add_model:
    name: obstacle_2
    file: package://moca_models/scene_objects/obstacle.sdf
- add_weld:
    parent: world
    child: obstacle_2::obstacle_body
    X_PC:
      translation: [3.5, -0.7, 0.0]
- add_model:
    name: obstacle_3
    file: package://moca_models/scene_objects/obstacle.sdf
- add_weld:
    parent: world
    child: obstacle_3::obstacle_body
    X_PC:
      translation: [5.0, 0.7, 0.0]
- add_frame:
    name: navigation_goal
    X_PF:
      base_frame: world
      translation: [6.0, 0.0, 0.0]
