# Preset: Allegro Hand, left (example-robot-data allegro_left_hand.urdf). The joint and link
# names are those of the right hand, so the fingers, limits and naming presets apply as they
# are. Load after the right-hand file, then a naming preset if you use an adapter:
#   --params-file config/allegro_right.yaml --params-file config/presets/allegro_left.yaml
#   [--params-file config/presets/allegro_ros2_naming.yaml]
# Check the thumb limits against your hand. The driver of a left hand may use another device
# prefix (its joints ahl_joint00 ...): then edit output.joint_map.driver.
# Keyed for the node at the root: for a node in a namespace (two hands), copy it under the
# node's full name (/left_hand/compliance_planner:) or /**: (the node refuses it otherwise).
compliance_planner:
  ros__parameters:
    hand:
      urdf_path: "example-robot-data:robots/allegro_hand_description/urdf/allegro_left_hand.urdf"
    planner:
      compliance_frame:
        # centre of the demo grasp's four fingertips on the left hand (the right file's,
        # mirrored in y), palm_link frame, m
        position: [0.079, -0.002, 0.068]
