# Fig. 5(a): the closet in front of the robot, its door closed; the handle is straight ahead of the
# base (y = 0) at 0.95 m height, 0.62 m ahead of panda_link0.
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
    name: closet
    file: package://moca_models/scene_objects/closet.sdf
- add_weld:
    parent: world
    child: closet::closet_body
    X_PC:
      translation: [0.85, -0.33, 0.0]
