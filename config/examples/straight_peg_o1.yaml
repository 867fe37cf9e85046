# Straight peg-in-hole, planar, three fingers, compliance centre O_1 (paper Fig. 2, eq. 12 and 13).
#
# Frames: compliance frame = grasp reference frame at O_1; y along the peg's axis (the insertion
# axis, stiff: L), x across it (compliant: S), phi about z. The peg is 20 mm wide: finger 1 pushes
# on its -x side, fingers 2 and 3 on its +x side. Each contact frame's x axis is the inward normal
# (angle 0 pushes along +x, angle pi along -x), so every finger's x spring acts along the
# operational x and its y spring along y, as in eq. 12 (columns 1K_fxx, 1K_fyy, 2K_fxx, ...).
#
# Positions were chosen so that the contacts give eq. 12's signs. The paper's influence
# coefficients are the magnitudes x_i, y_i of the offsets between contact i and O_1
# (x_1 = 0.01, y_1 = 0.02; x_2 = 0.01, y_2 = 0.03; x_3 = 0.01, y_3 = 0.02 m). With r_i measured
# from O_1 our rows give K_xphi = -sum r_iy K_ixx and K_yphi = sum r_ix K_iyy, so finger 1 sits at
# (-x_1, +y_1), finger 2 at (+x_2, +y_2) and finger 3 at (+x_3, -y_3): the x_phi row of B is
# (-y_1, -y_2, +y_3) and the y_phi row (-x_1, +x_2, +x_3), both of mixed sign.
#
# Classification (eq. 13): x_y forced to zero; x_phi and y_phi free; so the completely decoupled
# stiffness below (S = 200 N/m, L = 2000 N/m, K_phiphi = 0.3 N*m/rad) is plannable: feasible.
# (With these contacts K_phiphi can only be in [0.28, 0.32] N*m/rad once the other elements are
# fixed at these values.)
space: planar
compliance_center:
  position: [0.0, 0.0]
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
  - [200.0, 0.0, 0.0]
  - [0.0, 2000.0, 0.0]
  - [0.0, 0.0, 0.3]
