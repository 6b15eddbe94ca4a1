# Section V: drive to the closet 3 m ahead, open its door, move forward, take the drill from the
# shelf inside and pierce the wall on the left.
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
      translation: [3.6, -0.25, 0.0]
- add_model:
    name: drill
    file: package://moca_models/scene_objects/drill.sdf
    default_free_body_pose:
      # Standing on the shelf at the closet's closet_drill_spot frame (battery on the shelf), in
      # world coordinates: a base_frame here would make the closet the drill's joint parent and
      # filter out their contact.
      drill_body:
        translation: [3.74, -0.15, 0.9251]
        rotation: !Rpy { deg: [0.0, 0.0, 90.0] }
- add_model:
    name: wall
    file: package://moca_models/scene_objects/wall.sdf
- add_weld:
    parent: world
    child: wall::wall_body
    X_PC:
      translation: [3.45, 0.65, 0.0]
