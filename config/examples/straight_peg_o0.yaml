# Straight peg-in-hole, planar, three fingers, compliance centre O_0 (paper Fig. 2, eq. 14).
# INFEASIBLE ON PURPOSE: it asks K_xphi < 0, which eq. 14 rules out at O_0.
#
# Same peg and fingers as straight_peg_o1.yaml (contacts in the same reference frame, whose origin
# is O_1); only the compliance centre moves, to O_0 = (0, 0.05) m on the peg's axis, beyond
# fingers 1 and 2 along +y. Measured from O_0 all three contacts now have r_y < 0
# (r_1y = -0.03, r_2y = -0.02, r_3y = -0.07 m): "the signs of y_1 and y_2 in the third row of B
# are changed", the x_phi row becomes (+y_1, +y_2, +y_3) and K_xphi can only be positive (eq. 14);
# the y_phi row is unchanged (-x_1, +x_2, +x_3), so K_yphi stays free.
#
# The desired stiffness asks K_xphi = -1 N/rad (S = 200 N/m, L = 2000 N/m, K_yphi = 0,
# K_phiphi = 0.3 N*m/rad): `plan` reports infeasible with culprit x_phi ("can only be positive").
# Asking +psi_1 instead (eq. 14) would be plannable.
space: planar
compliance_center:
  position: [0.0, 0.05]
  orientation: 0.0
contacts:
  - name: f1
    position: [-0.01, 0.02]
    orientation: 0.0
    model: point_with_friction
  - name: f2
    position: [0.01, 0.03]
    orientation: 3.141592653589793
    model: point_with_friction
  - name: f3
    position: [0.01, -0.02]
    orientation: 3.141592653589793
    model: point_with_friction
desired_stiffness:
  - [200.0, 0.0, -1.0]
  - [0.0, 2000.0, 0.0]
  - [-1.0, 0.0, 0.3]
