# Preset: Allegro ROS 2 driver joint naming (ah_joint<F><J>: F = 0 thumb, 1 index, 2 middle,
# 3 ring; J = 0..3 base to tip), in the driver's order (thumb first), mapped from the
# example-robot-data URDF names (index joint_0.0-3.0, middle 4.0-7.0, ring 8.0-11.0, thumb
# 12.0-15.0). Load after the hand file:
#   --params-file config/allegro_right.yaml --params-file config/presets/allegro_ros2_naming.yaml
# Keyed for the node at the root: for a node in a namespace (two hands), copy it under the
# node's full name (/left_hand/compliance_planner:) or /**: (the node refuses it otherwise).
compliance_planner:
  ros__parameters:
    output:
      joint_map:
        planner: ["joint_12.0", "joint_13.0", "joint_14.0", "joint_15.0",  # thumb
                  "joint_0.0", "joint_1.0", "joint_2.0", "joint_3.0",      # index
                  "joint_4.0", "joint_5.0", "joint_6.0", "joint_7.0",      # middle
                  "joint_8.0", "joint_9.0", "joint_10.0", "joint_11.0"]    # ring
        driver: ["ah_joint00", "ah_joint01", "ah_joint02", "ah_joint03",
                 "ah_joint10", "ah_joint11", "ah_joint12", "ah_joint13",
                 "ah_joint20", "ah_joint21", "ah_joint22", "ah_joint23",
                 "ah_joint30", "ah_joint31", "ah_joint32", "ah_joint33"]
      allegro_ros2:
        node: "/dev_ah_v4"
        p_gain_name: "p_gain/{finger}/{joint}"
        d_gain_name: "d_gain/{finger}/{joint}"
        finger_labels: ["Thumb", "Index", "Middle", "Ring"]
        # driver units per N*m/rad and per N*m*s/rad: the driver does not state its units;
        # 1.0 sends SI values unchanged. Calibrate (docs/damping_and_adapters.md).
        stiffness_scale: 1.0
        damping_scale: 1.0
        rate: 5.0
        timeout: 2.0
