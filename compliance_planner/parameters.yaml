# The compliance_planner node's parameter schema, in generate_parameter_library's leaf format.
# Every leaf: type, description (units and frame), default_value unless required, read_only
# for structural items, validation. compliance_planner/parameters.py turns each leaf into a
# ParameterDescriptor and validates values against it (on set, with a reason naming the
# parameter, the bounds and the value). Groups under __map_hand.fingers exist once per finger.
# Custom validators (not in gpl): unit_quaternion<>, stiffness_layout<>, same_size_as<>,
# fixed_size_or_empty<>, nonzero_norm<>.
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
      description: "Finger names (ROS name tokens: they name the finger's topics); contacts carries one pose per finger in this order."
      validation:
        not_empty<>: null
        unique<>: null
        name_tokens<>: null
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
  contacts:
    frame:
      type: string
      default_value: "base"
      read_only: true
      description: "Frame of the contacts poses: base (every pose in hand.base_frame, header.frame_id = the base frame) or tip (pose i in finger i's tip-link frame hand.<finger>.tip_link, header.frame_id empty; placed in the base frame by forward kinematics from the latest joint_states)."
      validation:
        one_of<>: [["base", "tip"]]
    source:
      type: string
      default_value: "topic"
      read_only: true
      description: "Where the contacts come from: topic (the contacts PoseArray) or fingertips (no contact input: each finger with contacts.<finger>.in_contact touches at contacts.<finger>.link_offset with inward normal contacts.<finger>.normal, tip-link frame, so the grasp follows joint_states)."
      validation:
        one_of<>: [["topic", "fingertips"]]
    refresh_rate:
      type: double
      default_value: 50.0
      description: "Largest rate of the replans caused by joint_states when the contacts come from the kinematics (contacts.frame tip or contacts.source fingertips), Hz; latest joint states only; 0 = replan on every joint change."
      validation:
        bounds<>: [0.0, 2000.0]
    __map_hand.fingers:
      in_contact:
        type: bool
        default_value: true
        description: "contacts.source fingertips: the finger touches the object at its configured point (false = free-space gains), changeable at run time; unused with contacts.source topic."
      link_offset:
        type: double_array
        default_value: [0.0, 0.0, 0.0]
        description: "contacts.source fingertips: contact point on the finger's tip link, tip-link frame (hand.<finger>.tip_link), m."
        validation:
          fixed_size<>: [3]
          element_bounds<>: [-1.0, 1.0]
      normal:
        type: double_array
        default_value: [0.0, 0.0, 1.0]
        description: "contacts.source fingertips: inward normal of the object surface at the contact (the contact frame's z axis), tip-link frame, any nonzero length."
        validation:
          fixed_size<>: [3]
          nonzero_norm<>: null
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
        description: "Per-joint stiffness limit of the finger, joint order, N*m/rad; each > 0 and <= 1e6."
        validation:
          same_size_as<>: ["joints"]
          gt<>: [0.0]
          element_bounds<>: [0.0, 1.0e+6]
      joint_torque_max:
        type: double_array
        default_value: []
        description: "Per-joint torque limit of the finger, joint order, N*m, each > 0 and <= 1e6; empty = the URDF effort limits (each must be finite and > 0)."
        validation:
          same_size_as<>: ["joints", "empty"]
          gt<>: [0.0]
          element_bounds<>: [0.0, 1.0e+6]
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
      description: "Joint stiffness of every joint of a finger out of contact, N*m/rad (joint_stiffness = this times identity), clipped to limits.<finger>.joint_stiffness_max."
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
        default_value: []
        description: "Default compliance centre (used until compliance_frame is received), base frame, m; empty (not set) = the centroid of the active contacts, with the base frame's axes (orientation then ignored; said in the diagnostics)."
        validation:
          fixed_size_or_empty<>: [3]
          element_bounds<>: [-10.0, 10.0]
      orientation:
        type: double_array
        default_value: [0.0, 0.0, 0.0, 1.0]
        description: "Default compliance frame orientation, quaternion (x, y, z, w), base frame (used with an explicit planner.compliance_frame.position)."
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
      description: "Cartesian fingertip stiffness of a finger out of contact, isotropic, base frame, N/m, clipped to limits.fingertip_stiffness_max."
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
      description: "Rate of /diagnostics, Hz; a change of any status level, or a reason that appears or clears, is also published at once."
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
    executor:
      type: string
      default_value: "events"
      read_only: true
      description: "Executor that spins the node: events (rclpy.experimental.EventsExecutor, about 10x cheaper dispatch per message) or single_threaded (rclpy's SingleThreadedExecutor)."
      validation:
        one_of<>: [["events", "single_threaded"]]
    marker_scale:
      type: double
      default_value: 2.0e-5
      description: "Ellipsoid semi-axis per unit of principal stiffness of the translational block, m/(N/m)."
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
    durability:
      type: string
      default_value: "volatile"
      read_only: true
      description: "Durability of the setpoint inputs desired_stiffness, desired_stiffness_weights and compliance_frame: volatile, or transient_local to receive a latched setpoint published before the node started (every publisher of those topics must then offer transient_local). contacts and joint_states are always volatile."
      validation:
        one_of<>: [["volatile", "transient_local"]]
    output_depth:
      type: int
      default_value: 1
      read_only: true
      description: "History depth of the outputs."
      validation:
        bounds<>: [1, 1000]
  damping:
    compute:
      type: string
      default_value: "on_demand"
      read_only: true
      description: "When the node computes the damping outputs: on_demand (only while one of the fingers/<finger>/damping, joint_damping or joint_damping_diagonal topics has a subscriber, an adapter runs or the node records; /diagnostics says so otherwise) or always (every published step, as the offline replay)."
      validation:
        one_of<>: [["on_demand", "always"]]
    ratio:
      type: double
      default_value: 1.0
      description: "Damping ratio zeta asked for every mode of the joint and fingertip damping (fingers/<finger>/joint_damping, damping), dimensionless (1 = critical; the modes of K v = w^2 M v, w in rad/s)."
      validation:
        bounds<>: [0.0, 10.0]
    method:
      type: string
      default_value: "modal"
      description: "Damping synthesis: modal (D = M V diag(2 zeta w) V^T M from K and the URDF joint inertia M; every mode gets the ratio) or unit_mass (D = 2 zeta sqrtm(K), the ratio only when M = I)."
      validation:
        one_of<>: [["modal", "unit_mass"]]
    zero_mode_damping:
      type: double
      default_value: 0.0
      description: "Modal damping of zero-stiffness modes (modal method), 1/s: the damping along such a mode is this times M; 0 leaves them undamped."
      validation:
        bounds<>: [0.0, 1.0e+4]
    __map_hand.fingers:
      armature:
        type: double_array
        default_value: []
        description: "Rotor and gearbox inertia reflected to each joint of the finger, added to the diagonal of the URDF joint inertia, kg*m^2, joint order, each in [0, 1000]; empty = 0."
        validation:
          same_size_as<>: ["joints", "empty"]
          element_bounds<>: [0.0, 1000.0]
      joint_damping_max:
        type: double_array
        default_value: []
        description: "Upper limit of each diagonal D gain (joint_damping_diagonal) of the finger, N*m*s/rad, joint order, each in [0, 1e6]; empty = none."
        validation:
          same_size_as<>: ["joints", "empty"]
          element_bounds<>: [0.0, 1.0e+6]
  output:
    adapter:
      type: string_array
      default_value: []
      read_only: true
      description: "Hand-stack adapters fed with the planned gains after each publish (several at once): any of ros2_control, allegro_ros2, leap, cartesian; empty = none."
      validation:
        unique<>: null
        subset_of<>: [["ros2_control", "allegro_ros2", "leap", "cartesian"]]
    ramp_rate:
      type: double
      default_value: 50.0
      read_only: true
      description: "Rate of the adapters' ramp timers, which keep a gain ramp moving between plans, Hz."
      validation:
        gt<>: [0.0]
        lt_eq<>: [1000.0]
    joint_map:
      planner:
        type: string_array
        default_value: []
        read_only: true
        description: "Planner (URDF) joint names of the driver's joints, pairwise with output.joint_map.driver, in the driver's order; both empty = the planner's names and order."
        validation:
          unique<>: null
      driver:
        type: string_array
        default_value: []
        read_only: true
        description: "The driver's names of the joints in output.joint_map.planner, same order."
        validation:
          unique<>: null
    safety:
      stiffness_rate_max:
        type: double
        default_value: 50.0
        read_only: true
        description: "Largest change per second of a joint stiffness gain an adapter sends (ramp from the gains in force, never a step), N*m/rad/s; 0 = none (steps allowed)."
        validation:
          bounds<>: [0.0, 1.0e+9]
      damping_rate_max:
        type: double
        default_value: 5.0
        read_only: true
        description: "Largest change per second of a joint damping gain an adapter sends (ramp from the gains in force), N*m*s/rad/s; 0 = none (steps allowed)."
        validation:
          bounds<>: [0.0, 1.0e+9]
      __map_hand.fingers:
        stiffness_min:
          type: double_array
          default_value: []
          read_only: true
          description: "Lowest joint stiffness gain an adapter sends, per joint (1 value = every joint), N*m/rad; empty = 0."
          validation:
            same_size_as<>: ["joints", "empty", "one"]
            lower_element_bounds<>: [0.0]
        stiffness_max:
          type: double_array
          default_value: []
          read_only: true
          description: "Highest joint stiffness gain an adapter sends, per joint (1 value = every joint), N*m/rad; empty = limits.<finger>.joint_stiffness_max."
          validation:
            same_size_as<>: ["joints", "empty", "one"]
            lower_element_bounds<>: [0.0]
        damping_min:
          type: double_array
          default_value: []
          read_only: true
          description: "Lowest joint damping gain an adapter sends, per joint (1 value = every joint), N*m*s/rad; empty = 0."
          validation:
            same_size_as<>: ["joints", "empty", "one"]
            lower_element_bounds<>: [0.0]
        damping_max:
          type: double_array
          default_value: []
          read_only: true
          description: "Highest joint damping gain an adapter sends, per joint (1 value = every joint), N*m*s/rad; empty = none."
          validation:
            same_size_as<>: ["joints", "empty", "one"]
            lower_element_bounds<>: [0.0]
    ros2_control:
      mode:
        type: string
        default_value: "whole_hand"
        read_only: true
        description: "whole_hand (one message for the hand) or per_finger (one message per finger)."
        validation:
          one_of<>: [["whole_hand", "per_finger"]]
      topic:
        type: string
        default_value: ""
        read_only: true
        description: "Gain command topic ({finger} in it for per_finger); empty = joint_gain_controller/commands (whole_hand) or {finger}_gain_controller/commands (per_finger); with layout separate, the stiffness topic: empty = joint_stiffness_controller/commands or {finger}_stiffness_controller/commands."
      damping_topic:
        type: string
        default_value: ""
        read_only: true
        description: "Layout separate: the damping topic ({finger} in it for per_finger); empty = joint_damping_controller/commands (whole_hand) or {finger}_damping_controller/commands (per_finger)."
      joints:
        type: string_array
        default_value: []
        read_only: true
        description: "The controller's joint order, driver names (output.joint_map.driver); empty = the joint map's order."
        validation:
          unique<>: null
      layout:
        type: string
        default_value: "stiffness_damping"
        read_only: true
        description: "Message layout: stiffness, damping, stiffness_damping (all P then all D), interleaved (P0, D0, P1, D1, ...) or separate (stiffness on topic, damping on damping_topic: two stock forward command controllers, one per command interface)."
        validation:
          one_of<>: [["stiffness", "damping", "stiffness_damping", "interleaved", "separate"]]
      gains:
        type: string
        default_value: "diagonal"
        read_only: true
        description: "diagonal (one gain per joint) or matrix (K_theta then D_theta, m x m row-major over the message's joints, zero between fingers)."
        validation:
          one_of<>: [["diagonal", "matrix"]]
      stiffness_scale:
        type: double
        default_value: 1.0
        read_only: true
        description: "Controller stiffness units per N*m/rad (sent = scale x SI)."
        validation:
          gt<>: [0.0]
          lt_eq<>: [1.0e+9]
      damping_scale:
        type: double
        default_value: 1.0
        read_only: true
        description: "Controller damping units per N*m*s/rad (sent = scale x SI)."
        validation:
          gt<>: [0.0]
          lt_eq<>: [1.0e+9]
      initial_stiffness:
        type: double
        default_value: -1.0
        read_only: true
        description: "The controller's joint stiffness before the first command (its configured default; the ramp starts there, a topic cannot be read back), N*m/rad; -1 = not set, which the ros2_control adapter refuses (no default is safe: a wrong one is a step on activation)."
        validation:
          bounds<>: [-1.0, 1.0e+6]
      initial_damping:
        type: double
        default_value: -1.0
        read_only: true
        description: "The controller's joint damping before the first command, N*m*s/rad; -1 = not set, which the ros2_control adapter refuses."
        validation:
          bounds<>: [-1.0, 1.0e+6]
    allegro_ros2:
      node:
        type: string
        default_value: "/dev_ah_v4"
        read_only: true
        description: "The Allegro ROS 2 driver node (services <node>/get_parameters and <node>/set_parameters)."
        validation:
          not_empty<>: null
      p_gain_name:
        type: string
        default_value: "p_gain/{finger}/{joint}"
        read_only: true
        description: "Name template of a joint's P gain parameter on the driver; placeholders {finger} (finger_labels), {joint} (driver joint name), {finger_digit}, {joint_digit}."
        validation:
          not_empty<>: null
      d_gain_name:
        type: string
        default_value: "d_gain/{finger}/{joint}"
        read_only: true
        description: "Name template of a joint's D gain parameter on the driver (placeholders as p_gain_name)."
        validation:
          not_empty<>: null
      finger_labels:
        type: string_array
        default_value: ["Thumb", "Index", "Middle", "Ring"]
        read_only: true
        description: "The driver's finger label per finger digit F of ah_joint<F><J>."
        validation:
          not_empty<>: null
      stiffness_scale:
        type: double
        default_value: 1.0
        read_only: true
        description: "Driver P gain units per N*m/rad (sent = scale x SI; uncalibrated: the driver does not state its units)."
        validation:
          gt<>: [0.0]
          lt_eq<>: [1.0e+9]
      damping_scale:
        type: double
        default_value: 1.0
        read_only: true
        description: "Driver D gain units per N*m*s/rad (sent = scale x SI; uncalibrated)."
        validation:
          gt<>: [0.0]
          lt_eq<>: [1.0e+9]
      rate:
        type: double
        default_value: 5.0
        read_only: true
        description: "Largest number of SetParameters calls per second (one call in flight), Hz."
        validation:
          gt<>: [0.0]
          lt_eq<>: [1000.0]
      timeout:
        type: double
        default_value: 2.0
        read_only: true
        description: "Time after which an unanswered driver call is dropped and reported, s."
        validation:
          gt<>: [0.0]
          lt_eq<>: [3600.0]
    leap:
      topic:
        type: string
        default_value: "leap/recommended_gains"
        read_only: true
        description: "Topic of the recommended [kP, kD, fit_error_P, fit_error_D] (transient local)."
        validation:
          not_empty<>: null
      joints:
        type: string_array
        default_value: []
        read_only: true
        description: "Planner joint names in LEAP motor-id order; empty = the hand's joints in order."
        validation:
          unique<>: null
      joint_factors:
        type: double_array
        default_value: []
        read_only: true
        description: "Factor c of each motor, motor-id order: its register gain is c times kP (N*m/rad per N*m/rad); empty = 0.75 on motors 0, 4, 8 and 1 elsewhere (16 joints), else all 1."
        validation:
          lower_element_bounds<>: [0.0]
      stiffness_scale:
        type: double
        default_value: 1.0
        read_only: true
        description: "Dynamixel P gain register units per N*m/rad (uncalibrated)."
        validation:
          gt<>: [0.0]
          lt_eq<>: [1.0e+9]
      damping_scale:
        type: double
        default_value: 1.0
        read_only: true
        description: "Dynamixel D gain register units per N*m*s/rad (uncalibrated)."
        validation:
          gt<>: [0.0]
          lt_eq<>: [1.0e+9]
    cartesian:
      frame:
        type: string
        default_value: ""
        read_only: true
        description: "Frame (URDF link) of the Cartesian controllers' gains; empty = hand.base_frame."
      format:
        type: string
        default_value: "matrix"
        read_only: true
        description: "matrix (3x3 row-major, 9 values) or diagonal (x, y, z, rx, ry, rz: the diagonal in the frame, then the rotational gains)."
        validation:
          one_of<>: [["matrix", "diagonal"]]
      stiffness_topic:
        type: string
        default_value: "{finger}_cartesian_impedance/stiffness"
        read_only: true
        description: "Fingertip stiffness topic per finger, with {finger}."
        validation:
          not_empty<>: null
      damping_topic:
        type: string
        default_value: "{finger}_cartesian_impedance/damping"
        read_only: true
        description: "Fingertip damping topic per finger, with {finger}; empty = no damping sent."
      stiffness_scale:
        type: double
        default_value: 1.0
        read_only: true
        description: "Controller stiffness units per N/m (sent = scale x SI)."
        validation:
          gt<>: [0.0]
          lt_eq<>: [1.0e+9]
      damping_scale:
        type: double
        default_value: 1.0
        read_only: true
        description: "Controller damping units per N*s/m (sent = scale x SI)."
        validation:
          gt<>: [0.0]
          lt_eq<>: [1.0e+9]
      stiffness_max:
        type: double
        default_value: 0.0
        read_only: true
        description: "Largest fingertip stiffness sent per axis, N/m; 0 = none."
        validation:
          bounds<>: [0.0, 1.0e+6]
      damping_max:
        type: double
        default_value: 0.0
        read_only: true
        description: "Largest fingertip damping sent per axis, N*s/m; 0 = none."
        validation:
          bounds<>: [0.0, 1.0e+6]
      stiffness_rate_max:
        type: double
        default_value: 5000.0
        read_only: true
        description: "Largest change per second of a fingertip stiffness element sent (ramp from the stiffness in force), N/m/s; 0 = none (steps allowed)."
        validation:
          bounds<>: [0.0, 1.0e+9]
      damping_rate_max:
        type: double
        default_value: 500.0
        read_only: true
        description: "Largest change per second of a fingertip damping element sent (ramp from the damping in force), N*s/m/s; 0 = none (steps allowed)."
        validation:
          bounds<>: [0.0, 1.0e+9]
      initial_stiffness:
        type: double
        default_value: -1.0
        read_only: true
        description: "The Cartesian controller's stiffness before the first command, isotropic (the ramp starts there), N/m; -1 = not set, which the cartesian adapter refuses (no default is safe: a wrong one is a step on activation)."
        validation:
          bounds<>: [-1.0, 1.0e+6]
      initial_damping:
        type: double
        default_value: -1.0
        read_only: true
        description: "The Cartesian controller's damping before the first command, isotropic, N*s/m; -1 = not set, which the cartesian adapter refuses."
        validation:
          bounds<>: [-1.0, 1.0e+6]
      rotational_stiffness:
        type: double
        default_value: 0.0
        read_only: true
        description: "Rotational stiffness sent in the diagonal format (rx, ry, rz), N*m/rad."
        validation:
          bounds<>: [0.0, 1.0e+6]
      rotational_damping:
        type: double
        default_value: 0.0
        read_only: true
        description: "Rotational damping sent in the diagonal format (rx, ry, rz), N*m*s/rad."
        validation:
          bounds<>: [0.0, 1.0e+6]
  record:
    path:
      type: string
      default_value: ""
      read_only: true
      description: "MCAP file the node records its inputs (as received) and outputs (as published) to, under their resolved topic names; closed on shutdown; empty = no recording."
