# Fig. 5(b): the closet ahead with its door open and the 2 kg drill on its shelf, bit pointing left;
# the wall on the robot's left with the drilling target.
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
    default_joint_positions:
      closet_door_hinge: [1.7]
- add_weld:
    parent: world
    child: closet::closet_body
    X_PC:
      translation: [0.75, -0.25, 0.0]
- add_model:
    name: drill
    file: package://moca_models/scene_objects/drill.sdf
    default_free_body_pose:
      # Standing on the shelf at the closet's closet_drill_spot frame (battery on the shelf), in
      # world coordinates: a base_frame here would make the closet the drill's joint parent and
      # filter out their contact.
      drill_body:
        translation: [0.89, -0.15, 0.9251]
        rotation: !Rpy { deg: [0.0, 0.0, 90.0] }
- add_model:
    name: wall
    file: package://moca_models/scene_objects/wall.sdf
- add_weld:
    parent: world
    child: wall::wall_body
    X_PC:
      translation: [0.6, 0.55, 0.0]
