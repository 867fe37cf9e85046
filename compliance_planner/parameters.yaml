# The compliance_planner node's parameter schema, in generate_parameter_library's leaf format.
# Every leaf: type, description (units and frame), default_value unless required, read_only
# for structural items, validation. compliance_planner/parameters.py turns each leaf into a
# ParameterDescriptor and validates values against it (on set, with a reason naming the
# parameter, the bounds and the value). Groups under __map_hand.fingers exist once per finger.
# Custom validators (not in gpl): unit_quaternion<>, stiffness_layout<>, same_size_as<>.
compliance_planner:
  hand:
    urdf_path:
      type: string
      default_value: ""
      read_only: true
      description: "URDF of the hand: a file path, package://<pkg>/<path> or example-robot-data:<path>; empty = use hand.robot_description."
    robot_description:
      type: string
      default_value: ""
      read_only: true
      description: "URDF XML of the hand (the conventional robot_description), used when hand.urdf_path is empty."
    base_frame:
      type: string
      read_only: true
      description: "URDF link in which every input and output is expressed (contacts, compliance frame, fingertip stiffness)."
      validation:
        not_empty<>: null
    fingers:
      type: string_array
      read_only: true
      description: "Finger names; contacts carries one pose per finger in this order."
      validation:
        not_empty<>: null
        unique<>: null
    __map_hand.fingers:
      joints:
        type: string_array
        read_only: true
        description: "Joint names of the finger, proximal first (order of the joint_stiffness rows and columns)."
        validation:
          not_empty<>: null
          unique<>: null
      tip_link:
        type: string
        read_only: true
        description: "Distal link of the finger (below its last joint through fixed joints only)."
        validation:
          not_empty<>: null
      contact_offset:
        type: double_array
        default_value: [0.0, 0.0, 0.0]
        read_only: true
        description: "Default contact point on the tip link (markers of fingers out of contact), tip-link frame, m."
        validation:
          fixed_size<>: [3]
  limits:
    max_deflection:
      type: double
      default_value: 0.01
      description: "Largest fingertip deflection the joint torque limits must allow for, m (bounds the springs)."
      validation:
        gt<>: [0.0]
        lt_eq<>: [1.0]
    fingertip_stiffness_max:
      type: double
      default_value: 2000.0
      description: "Cap on every planned spring, N/m (N*m/rad for a torsion spring)."
      validation:
        gt_eq<>: [0.0]
        lt_eq<>: [1.0e+6]
    __map_hand.fingers:
      joint_stiffness_max:
        type: double_array
        description: "Per-joint stiffness limit of the finger, joint order, N*m/rad."
        validation:
          same_size_as<>: ["joints"]
          lower_element_bounds<>: [0.0]
      joint_torque_max:
        type: double_array
        default_value: []
        description: "Per-joint torque limit of the finger, joint order, N*m; empty = the URDF effort limits."
        validation:
          same_size_as<>: ["joints", "empty"]
          lower_element_bounds<>: [0.0]
  gains:
    null_space_stiffness:
      type: double
      default_value: 0.05
      description: "Joint stiffness put on the null space of a redundant finger in contact, N*m/rad."
      validation:
        bounds<>: [0.0, 1000.0]
    free_space_joint_stiffness:
      type: double
      default_value: 0.5
      description: "Joint stiffness of every joint of a finger out of contact, N*m/rad (joint_stiffness = this times identity)."
      validation:
        bounds<>: [0.0, 1000.0]
    singular_value_min:
      type: double
      default_value: 0.005
      description: "Singular values of a contact Jacobian below this are lost directions (singular finger), m/rad."
      validation:
        bounds<>: [0.0, 1.0]
  planner:
    contact_model:
      type: string
      default_value: "point_with_friction"
      read_only: true
      description: "Contact model of every finger: point_with_friction (springs along the contact frame's x, y, z) or frictionless (z, the inward normal, only)."
      validation:
        one_of<>: [["point_with_friction", "frictionless"]]
    compliance_frame:
      position:
        type: double_array
        default_value: [0.0, 0.0, 0.1]
        description: "Default compliance centre (used until compliance_frame is received), base frame, m."
        validation:
          fixed_size<>: [3]
          element_bounds<>: [-10.0, 10.0]
      orientation:
        type: double_array
        default_value: [0.0, 0.0, 0.0, 1.0]
        description: "Default compliance frame orientation, quaternion (x, y, z, w), base frame."
        validation:
          fixed_size<>: [4]
          unit_quaternion<>: null
    spring_min:
      type: double
      default_value: 0.0
      description: "Lower bound of every planned spring, N/m; joint limits may lower it for a finger (WARN)."
      validation:
        bounds<>: [0.0, 1.0e+6]
    spring_max:
      type: double
      default_value: 2000.0
      description: "Upper bound of every planned spring, N/m (combined with the joint-limit bounds and limits.fingertip_stiffness_max)."
      validation:
        bounds<>: [0.0, 1.0e+6]
    weights:
      type: double_array
      default_value: []
      description: "Default element weights of desired_stiffness (until desired_stiffness_weights is received): 36 values (6x6 row-major) or 21 (upper triangle), >= 0, 0 = don't care, compliance frame; empty = all 1."
      validation:
        stiffness_layout<>: ["empty"]
        lower_element_bounds<>: [0.0]
    free_space_stiffness:
      type: double
      default_value: 50.0
      description: "Cartesian fingertip stiffness of a finger out of contact, isotropic, base frame, N/m."
      validation:
        bounds<>: [0.0, 1.0e+5]
    max_stiffness_rate:
      type: double
      default_value: 0.0
      description: "Largest rate of change of any fingertip stiffness element (fingers/<finger>/stiffness), N/m/s; 0 = unlimited."
      validation:
        bounds<>: [0.0, 1.0e+9]
    max_joint_stiffness_rate:
      type: double
      default_value: 0.0
      description: "Largest rate of change of any joint stiffness element (joint_stiffness and joint_stiffness_diagonal), N*m/rad/s; 0 = unlimited."
      validation:
        bounds<>: [0.0, 1.0e+9]
  timeouts:
    input:
      type: double
      default_value: 0.5
      description: "Age after which a watched input is stale, s (receive time); 0 = never stale."
      validation:
        bounds<>: [0.0, 3600.0]
    watched_inputs:
      type: string_array
      default_value: ["contacts", "joint_states"]
      description: "Inputs whose age is watched: any of contacts, joint_states, desired_stiffness."
      validation:
        unique<>: null
        subset_of<>: [["contacts", "joint_states", "desired_stiffness"]]
    on_stale:
      type: string
      default_value: "ramp_to_free_space"
      description: "When a watched input is stale: hold (publish nothing new; controllers keep the last safe setpoint) or ramp_to_free_space (move every finger to its free-space gains at the maximum rates)."
      validation:
        one_of<>: [["hold", "ramp_to_free_space"]]
  publish:
    mode:
      type: string
      default_value: "on_input"
      read_only: true
      description: "on_input: plan and publish on each new desired_stiffness, contacts, compliance_frame or weights; timer: plan on change and publish at publish.rate."
      validation:
        one_of<>: [["on_input", "timer"]]
    rate:
      type: double
      default_value: 100.0
      read_only: true
      description: "Publishing rate in timer mode, Hz."
      validation:
        gt<>: [0.0]
        lt_eq<>: [2000.0]
    watchdog_rate:
      type: double
      default_value: 50.0
      read_only: true
      description: "Rate of the staleness and rate-limit checks in on_input mode (continues a ramp between inputs), Hz."
      validation:
        gt<>: [0.0]
        lt_eq<>: [2000.0]
    diagnostics_rate:
      type: double
      default_value: 1.0
      read_only: true
      description: "Rate of /diagnostics, Hz; a change of any status level or message is also published at once."
      validation:
        gt<>: [0.0]
        lt_eq<>: [100.0]
    markers_rate:
      type: double
      default_value: 10.0
      read_only: true
      description: "Rate of ~/markers, Hz; 0 = no markers."
      validation:
        bounds<>: [0.0, 100.0]
    marker_scale:
      type: double
      default_value: 2.0e-5
      description: "Ellipsoid semi-axis per unit of principal stiffness, m/(N/m) (rotational block: m/(N*m/rad))."
      validation:
        gt<>: [0.0]
        lt_eq<>: [1.0]
  qos:
    depth:
      type: int
      default_value: 1
      read_only: true
      description: "History depth (KEEP_LAST) of desired_stiffness, desired_stiffness_weights, contacts and compliance_frame: 1 keeps only the latest."
      validation:
        bounds<>: [1, 1000]
    joint_states_depth:
      type: int
      default_value: 10
      read_only: true
      description: "History depth of joint_states (several publishers may split the joints; all parts must survive)."
      validation:
        bounds<>: [1, 1000]
    reliability:
      type: string
      default_value: "reliable"
      read_only: true
      description: "Reliability of the input subscriptions: reliable or best_effort (outputs are always reliable)."
      validation:
        one_of<>: [["reliable", "best_effort"]]
    output_depth:
      type: int
      default_value: 1
      read_only: true
      description: "History depth of the outputs."
      validation:
        bounds<>: [1, 1000]
