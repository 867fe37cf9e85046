# Right-angled (L-type) peg-in-hole, planar, three fingers (paper Fig. 3b, eq. 17 and 18).
#
# The mirror image of l_peg_left.yaml about the stem's axis: same frames and contact models, the
# peg's arm sticks out to +x at 30-50 mm above the centre (lower face y = 0.03, upper face
# y = 0.05 m); fingers 1 and 3 press on the upper face (inward normal -y, angle -pi/2), finger 2
# on the lower face (normal +y, angle +pi/2). Every finger's x spring acts along the operational
# y and its y spring along x (eq. 17's columns).
#
# Positions: the paper's coefficients are y_i = +r_ix and x_i = r_iy (every contact is up and to
# the right of the centre): (y_1, x_1) = (0.03, 0.05), (y_2, x_2) = (0.04, 0.03),
# (y_3, x_3) = (0.05, 0.05) m. The x_phi row of B is (-x_1, -x_2, -x_3), negative as for the left
# peg, and the y_phi row (+y_1, +y_2, +y_3): K_yphi is sign-fixed positive (eq. 18).
#
# Desired stiffness (eq. 18): S = 200 N/m, L = 2000 N/m, K_xphi = -psi_1 = -8 N/rad,
# K_yphi = +psi_2 = +80 N/rad, K_phiphi = 3.6 N*m/rad. Feasible.
space: planar
compliance_center:
  position: [0.0, 0.0]
  orientation: 0.0
contacts:
  - name: f1
    position: [0.03, 0.05]
    orientation: -1.5707963267948966
    model: point_with_friction
  - name: f2
    position: [0.04, 0.03]
    orientation: 1.5707963267948966
    model: point_with_friction
  - name: f3
    position: [0.05, 0.05]
    orientation: -1.5707963267948966
    model: point_with_friction
desired_stiffness:
  - [200.0, 0.0, -8.0]
  - [0.0, 2000.0, 80.0]
  - [-8.0, 80.0, 3.6]
