# The valve ahead of the robot: wheel axis vertical at 0.85 m, 0.75 m ahead of the base centre.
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
    name: valve
    file: package://moca_models/scene_objects/valve.sdf
- add_weld:
    parent: world
    child: valve::valve_stand
    X_PC:
      translation: [0.80, 0.0, 0.0]
