# Allegro Hand (right), from example-robot-data 6.0.0. Units SI; see docs/hands.md.
# Groups owned by the hand model: hand.*, limits.*, gains.*; the node appends its own groups.
compliance_planner:
  ros__parameters:
    hand:
      # example-robot-data:<path> = package://example-robot-data/<path> (resolved via the
      # ament index, the installed example-robot-data distribution or its cmeel prefix)
      urdf_path: "example-robot-data:robots/allegro_hand_description/urdf/allegro_right_hand.urdf"
      robot_description: ""
      base_frame: "palm_link"
      fingers: ["index", "middle", "ring", "thumb"]
      index:
        joints: ["joint_0.0", "joint_1.0", "joint_2.0", "joint_3.0"]
        tip_link: "link_3.0_tip"
        contact_offset: [0.0, 0.0, 0.0]
      middle:
        joints: ["joint_4.0", "joint_5.0", "joint_6.0", "joint_7.0"]
        tip_link: "link_7.0_tip"
        contact_offset: [0.0, 0.0, 0.0]
      ring:
        joints: ["joint_8.0", "joint_9.0", "joint_10.0", "joint_11.0"]
        tip_link: "link_11.0_tip"
        contact_offset: [0.0, 0.0, 0.0]
      thumb:
        joints: ["joint_12.0", "joint_13.0", "joint_14.0", "joint_15.0"]
        tip_link: "link_15.0_tip"
        contact_offset: [0.0, 0.0, 0.0]
    # --- contacts (planner_node; schema: compliance_planner/parameters.yaml) ---
    contacts:
      frame: "base"      # base: contacts poses in palm_link; tip: pose i in finger i's tip link
      source: "topic"    # topic: the contacts PoseArray; fingertips: the points below
      refresh_rate: 50.0  # Hz, replans caused by joint_states (contacts from kinematics)
      # Fingertip contacts (source fingertips), tip-link frame: each link_*_tip carries the
      # URDF's collision sphere of radius 0.012 m centred at its origin; the point is on that
      # sphere at 45 deg between the flexion side (+x: distal joints turn about +y) and the
      # end of the finger (+z), r * (1, 0, 1) / sqrt(2); normal = the sphere's outward
      # normal there (the object's inward normal). See docs/node.md.
      index:
        in_contact: true
        link_offset: [0.0084853, 0.0, 0.0084853]
        normal: [0.7071068, 0.0, 0.7071068]
      middle:
        in_contact: true
        link_offset: [0.0084853, 0.0, 0.0084853]
        normal: [0.7071068, 0.0, 0.7071068]
      ring:
        in_contact: true
        link_offset: [0.0084853, 0.0, 0.0084853]
        normal: [0.7071068, 0.0, 0.7071068]
      thumb:
        in_contact: true
        link_offset: [0.0084853, 0.0, 0.0084853]
        normal: [0.7071068, 0.0, 0.7071068]
    limits:
      max_deflection: 0.008
      fingertip_stiffness_max: 2000.0
      index:
        joint_stiffness_max: [10.0, 10.0, 10.0, 10.0]
        joint_torque_max: [0.7, 0.7, 0.7, 0.7]
      middle:
        joint_stiffness_max: [10.0, 10.0, 10.0, 10.0]
        joint_torque_max: [0.7, 0.7, 0.7, 0.7]
      ring:
        joint_stiffness_max: [10.0, 10.0, 10.0, 10.0]
        joint_torque_max: [0.7, 0.7, 0.7, 0.7]
      thumb:
        joint_stiffness_max: [12.0, 12.0, 12.0, 12.0]
        joint_torque_max: [0.7, 0.7, 0.7, 0.7]
    gains:
      null_space_stiffness: 0.05
      free_space_joint_stiffness: 0.5
      singular_value_min: 0.005
    # --- node groups (planner_node; schema and units: compliance_planner/parameters.yaml) ---
    planner:
      contact_model: "point_with_friction"
      compliance_frame:
        # centre of the demo grasp's four fingertips, palm_link frame, m
        position: [0.079, 0.002, 0.068]
        orientation: [0.0, 0.0, 0.0, 1.0]  # x, y, z, w
      spring_min: 0.0
      spring_max: 2000.0
      # planner.weights: 36 or 21 values; not set = all 1
      free_space_stiffness: 50.0
      max_stiffness_rate: 5000.0
      max_joint_stiffness_rate: 50.0
    timeouts:
      input: 0.5
      watched_inputs: ["contacts", "joint_states"]
      on_stale: "ramp_to_free_space"
    publish:
      mode: "on_input"
      rate: 100.0
      watchdog_rate: 50.0
      diagnostics_rate: 1.0
      markers_rate: 10.0
      marker_scale: 1.0e-4
    qos:
      depth: 1
      joint_states_depth: 10
      reliability: "reliable"
      durability: "volatile"
      output_depth: 1
