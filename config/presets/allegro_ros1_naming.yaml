# Preset: Allegro ROS 1 joint naming (joint_0.0 ... joint_15.0, index first), the names of the
# example-robot-data URDF and of the ROS 1 allegro_hand driver. Load after the hand file:
#   --params-file config/allegro_right.yaml --params-file config/presets/allegro_ros1_naming.yaml
# The map is the identity: the controller's joints are the URDF's, in this order.
# (The allegro_ros2 adapter needs ah_jointXY names: use allegro_ros2_naming.yaml for it.)
# Keyed for the node at the root: for a node in a namespace (two hands), copy it under the
# node's full name (/left_hand/compliance_planner:) or /**: (the node refuses it otherwise).
compliance_planner:
  ros__parameters:
    output:
      joint_map:
        planner: ["joint_0.0", "joint_1.0", "joint_2.0", "joint_3.0",      # index
                  "joint_4.0", "joint_5.0", "joint_6.0", "joint_7.0",      # middle
                  "joint_8.0", "joint_9.0", "joint_10.0", "joint_11.0",    # ring
                  "joint_12.0", "joint_13.0", "joint_14.0", "joint_15.0"]  # thumb
        driver: ["joint_0.0", "joint_1.0", "joint_2.0", "joint_3.0",
                 "joint_4.0", "joint_5.0", "joint_6.0", "joint_7.0",
                 "joint_8.0", "joint_9.0", "joint_10.0", "joint_11.0",
                 "joint_12.0", "joint_13.0", "joint_14.0", "joint_15.0"]
