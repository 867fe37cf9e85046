# The L-peg of l_peg_3d.yaml with its springs given: an input for `compliance-planner forward`.
#
# Same grasp, contact for contact (see l_peg_3d.yaml for the frames and the paper's eq. 21). Every
# contact carries the springs that l_peg_3d.yaml's desired stiffness was built from: 2000 N/m
# along its x axis (the operational z, the stem) and 200 N/m along y and z. So
#     compliance-planner forward config/examples/forward/l_peg_3d_springs.yaml --json
# prints the K_o that `compliance-planner plan config/examples/l_peg_3d.yaml` achieves (that
# plan is feasible and unique: its springs are these). Springs on a contact make it passive, so
# `plan` and `analyze` find no spring to plan here: this file is for `forward`; it is not a paper
# case.
space: spatial
compliance_center:
  position: [0.0, 0.0, 0.0]
  orientation: [0.0, 0.0, 0.0, 1.0]
contacts:
  - name: f1
    position: [-0.03, 0.02, 0.05]
    orientation: [0.0, 0.7071067811865476, 0.0, 0.7071067811865476]
    model: point_with_friction
    stiffness: [2000.0, 200.0, 200.0]  # N/m along the contact's x, y, z
  - name: f2
    position: [-0.03, -0.02, 0.04]
    orientation: [0.0, 0.7071067811865476, 0.0, 0.7071067811865476]
    model: point_with_friction
    stiffness: [2000.0, 200.0, 200.0]  # N/m along the contact's x, y, z
  - name: f3
    position: [-0.04, 0.01, 0.06]
    orientation: [0.0, 0.7071067811865476, 0.0, 0.7071067811865476]
    model: point_with_friction
    stiffness: [2000.0, 200.0, 200.0]  # N/m along the contact's x, y, z
  - name: f4
    position: [-0.04, -0.01, 0.05]
    orientation: [0.0, 0.7071067811865476, 0.0, 0.7071067811865476]
    model: point_with_friction
    stiffness: [2000.0, 200.0, 200.0]  # N/m along the contact's x, y, z
  - name: f5
    position: [-0.05, 0.015, 0.07]
    orientation: [0.0, 0.7071067811865476, 0.0, 0.7071067811865476]
    model: point_with_friction
    stiffness: [2000.0, 200.0, 200.0]  # N/m along the contact's x, y, z
