# Left-angled (L-type) peg-in-hole, planar, three fingers (paper Fig. 3a, eq. 15 and 16).
#
# Frames: compliance frame = grasp reference frame, origin at the compliance centre on the peg's
# stem; y along the stem (the insertion axis, stiff: L), x across it (S), phi about z. The peg's
# arm sticks out to -x at 30-50 mm above the centre (its lower face at y = 0.03, its upper face at
# y = 0.05 m); fingers 1 and 3 press on the upper face (inward normal -y, angle -pi/2), finger 2
# on the lower face (normal +y, angle +pi/2). Each contact frame's x axis is its inward normal, so
# every finger's x spring acts along the operational y and its y spring along x, as the columns
# of eq. 15 show (a 1 in the y_y row under iK_fxx, in the x_x row under iK_fyy).
#
# Positions: with r_i measured from the centre our rows give K_yphi = sum r_ix K_ixx and
# K_xphi = -sum r_iy K_iyy, so the paper's coefficients are y_i = -r_ix and x_i = r_iy, all
# positive because every contact is up and to the left of the centre:
# (y_1, x_1) = (0.03, 0.05), (y_2, x_2) = (0.04, 0.03), (y_3, x_3) = (0.05, 0.05) m.
# The x_phi row of B is (-x_1, -x_2, -x_3) and the y_phi row (-y_1, -y_2, -y_3): both sign-fixed
# negative, as eq. 16 says.
#
# Desired stiffness (eq. 16): S = 200 N/m, L = 2000 N/m, K_xphi = -psi_1 = -8 N/rad,
# K_yphi = -psi_2 = -80 N/rad, K_phiphi = 3.6 N*m/rad (the rotational stiffness cannot be much
# smaller here: the stiff y springs act 30-50 mm from the centre). Feasible.
space: planar
compliance_center:
  position: [0.0, 0.0]
  orientation: 0.0
contacts:
  - name: f1
    position: [-0.03, 0.05]
    orientation: -1.5707963267948966
    model: point_with_friction
  - name: f2
    position: [-0.04, 0.03]
    orientation: 1.5707963267948966
    model: point_with_friction
  - name: f3
    position: [-0.05, 0.05]
    orientation: -1.5707963267948966
    model: point_with_friction
desired_stiffness:
  - [200.0, 0.0, -8.0]
  - [0.0, 2000.0, -80.0]
  - [-8.0, -80.0, 3.6]
