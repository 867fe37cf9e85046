# Left-angled (L-type) peg-in-hole in 3D, one five-fingered hand (paper Fig. 5a, eq. 21 and 22).
#
# Frames: compliance frame = grasp reference frame, origin at the compliance centre near the tip
# of the peg's stem; z along the stem (the insertion axis, stiff: L), x and y across it. The
# peg's arm sticks out to -x. As eq. 21's columns require, every finger's x spring acts along the
# operational z axis (contact x = -z), its y spring along y and its z spring (the normal) along
# +x: each contact frame is the compliance frame turned +90 deg about y, quaternion
# (0, sin 45deg, 0, cos 45deg); a spring's sign does not enter g g^T. The
# fingertip frames are parallel, as in the paper's idealisation (the hand presses along +x).
#
# Positions: for a spring along d at r (measured from the centre) our row is g = [d, r x d];
# matching all 21 rows of eq. 21 term by term fixes r_i = (-z_i, s_i y_i, x_i) with
# s = (+, -, +, -, +): fingers 1, 3, 5 on the +y side of the stem, 2 and 4 on the -y side, all
# above the centre (r_z = x_i) and on the arm's side (r_x = -z_i). The paper's coefficients
# here (m): x = (0.05, 0.04, 0.06, 0.05, 0.07), y = (0.02, 0.02, 0.01, 0.01, 0.015),
# z = (0.03, 0.03, 0.04, 0.04, 0.05). Finger 5's rx_rx entries are (y_5^2, x_5^2, 0) (erratum in
# docs/theory.md; the extraction prints (y_5^2, 0, x_5^2)).
#
# Classification (eq. 22): rows 5, 9, 11, 14, 18 sign-fixed: x_ry +, y_rx -, y_rz -, z_ry +,
# rx_rz +; x_rz, z_rx, rx_ry, ry_rz free; x_y, x_z, x_rx, y_z, y_ry, z_rz forced to zero.
# 15 nonzero rows, 15 springs, rank 15.
#
# Desired stiffness: the K_o of springs K_fxx = 2000 N/m (along z), K_fyy = K_fzz = 200 N/m on
# every finger: S = 1000 N/m across, L = 10000 N/m along the stem, +psi_1 = 54 (x_ry),
# -psi_3 = -54 (y_rx), -psi_4 = -38 (y_rz), +psi_6 = 380 (z_ry) N/rad, +psi_8 = 2.12 (rx_rz)
# N*m/rad; the free couplings take the values these springs give. Eq. 22 also asks rz_rz large
# and rx_rx, ry_ry small: with this grasp rz_rz comes from the lateral (S) springs only and the
# stiff z springs also stiffen rx and ry, so the rotational diagonal here is what the grasp gives.
# Feasible (B is square and invertible over the nonzero rows: the plan is unique).
space: spatial
compliance_center:
  position: [0.0, 0.0, 0.0]
  orientation: [0.0, 0.0, 0.0, 1.0]
contacts:
  - name: f1
    position: [-0.03, 0.02, 0.05]
    orientation: [0.0, 0.7071067811865476, 0.0, 0.7071067811865476]
    model: point_with_friction
  - name: f2
    position: [-0.03, -0.02, 0.04]
    orientation: [0.0, 0.7071067811865476, 0.0, 0.7071067811865476]
    model: point_with_friction
  - name: f3
    position: [-0.04, 0.01, 0.06]
    orientation: [0.0, 0.7071067811865476, 0.0, 0.7071067811865476]
    model: point_with_friction
  - name: f4
    position: [-0.04, -0.01, 0.05]
    orientation: [0.0, 0.7071067811865476, 0.0, 0.7071067811865476]
    model: point_with_friction
  - name: f5
    position: [-0.05, 0.015, 0.07]
    orientation: [0.0, 0.7071067811865476, 0.0, 0.7071067811865476]
    model: point_with_friction
desired_stiffness:
  - [1000.0, 0.0, 0.0, 0.0, 54.0, -3.0]
  - [0.0, 1000.0, 0.0, -54.0, 0.0, -38.0]
  - [0.0, 0.0, 10000.0, 30.0, 380.0, 0.0]
  - [0.0, -54.0, 30.0, 5.47, 1.5, 2.12]
  - [54.0, 0.0, 380.0, 1.5, 18.02, -0.27]
  - [-3.0, -38.0, 0.0, 2.12, -0.27, 1.745]
