# T-type peg-in-hole with two hands, planar, compliance centre O_2 (paper Fig. 4, eq. 19 and 20).
#
# Frames: the grasp reference frame's origin O_1 is on the stem's axis below the T's crossbar;
# the compliance frame keeps its axes: y along the stem (the insertion axis, stiff: L), x across
# it (S), phi about z. The crossbar's lower face is at y = 0.03 m, its upper face at y = 0.05 m.
# Hand "left" holds the left arm exactly as in l_peg_left.yaml (eq. 15), hand "right" holds the
# right arm exactly as in l_peg_right.yaml (eq. 17): fingers 1 and 3 of each hand on the upper
# face (inward normal -y, angle -pi/2), finger 2 on the lower face (normal +y, angle +pi/2);
# every finger's x spring acts along the operational y, its y spring along x. Contacts carry
# `hand:`; B = [B_left B_right] (eq. 20), columns in file order.
#
# O_2 = (-0.035, 0) m: the centre moved 35 mm to the left, under the left arm, between left_f1
# (x = -0.03) and the other left fingers. Measured from O_2, left_f1 has r_x = +0.005 m: "the
# sign of y_1 in (15) changes into negative" and the left hand's y_phi entries become
# (+y_1, -y_2, -y_3). The paper also flips y_2 of the right hand (eq. 17); with the two hands on
# opposite arms no single centre does both (that needs a right-hand finger to the left of a
# left-hand finger), and either flip alone leaves the classification unchanged: K_yphi free,
# K_xphi still sign-fixed negative (every contact stays above O_2).
#
# Desired stiffness: S = 400 N/m, L = 4000 N/m, K_xphi = -psi_1 = -16 N/rad, K_yphi = 0,
# K_phiphi = 3 N*m/rad (reachable: [0.78, 5.78] with the other elements at these values).
# Feasible.
space: planar
compliance_center:
  position: [-0.035, 0.0]
  orientation: 0.0
contacts:
  - {name: left_f1, hand: left, position: [-0.03, 0.05], orientation: -1.5707963267948966}
  - {name: left_f2, hand: left, position: [-0.04, 0.03], orientation: 1.5707963267948966}
  - {name: left_f3, hand: left, position: [-0.05, 0.05], orientation: -1.5707963267948966}
  - {name: right_f1, hand: right, position: [0.03, 0.05], orientation: -1.5707963267948966}
  - {name: right_f2, hand: right, position: [0.04, 0.03], orientation: 1.5707963267948966}
  - {name: right_f3, hand: right, position: [0.05, 0.05], orientation: -1.5707963267948966}
desired_stiffness:
  - [400.0, 0.0, -16.0]
  - [0.0, 4000.0, 0.0]
  - [-16.0, 0.0, 3.0]
