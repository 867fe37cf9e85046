# Writing with a pen, thumb + index + middle finger + the saddle as a passive virtual finger,
# compliance centre O_c1 between the pen's tip and the fingers (paper Fig. 8-10, eq. 23-25).
#
# Frames: grasp reference frame at the pen's tip, z along the pen's axis pointing to the tip (the
# pen's body is at z < 0), x and y across it (the section A-A' of Fig. 9). The pen's radius is
# 4.24 mm; thumb (finger 1), index (2) and middle finger (3) touch it in the second, first and
# fourth quarter of the section, 22-30 mm from the tip; the saddle between thumb and index
# (finger 4, the virtual finger of Fig. 10) holds it 90 mm from the tip. As eq. 24-27 assume,
# every fingertip's x, y and z springs act along the pen's x, y and z (contact frames parallel to
# the compliance frame; with no preload forces given, which axis is called the normal plays no
# role). The saddle is passive: it slides along z and turns about x and y, so it is a contact
# with fixed springs K_x = K_y = 300 N/m and K_z = 0; it enters K_o as a fixed contribution and
# only the 9 springs of the three real fingers are planned (docs/theory.md, eq. 10: K_fixed).
#
# For a spring along x at r (from the centre) our row gives K_xry = r_z K_xx; along y,
# K_yrx = -r_z K_yy: the paper's z_i of eq. 24-27 is |r_iz|, its sign set by the side of the
# centre on which contact i lies along the pen.
#
# O_c1 = (0, 0, -0.010) m: all four contacts lie behind it (r_z < 0), so the x_ry row of B is
# (-z_1, -z_2, -z_3) and the y_rx row (+z_1, +z_2, +z_3) (eq. 24, 25), and the saddle adds
# -z_4 K_4xx and +z_4 K_4yy: K_xry only negative, K_yrx only positive.
#
# Desired stiffness (eq. 23): elements marked (x) in eq. 23 (x_x, y_y and the rz row) have
# weight 0; zero where eq. 23 has 0; S = 300 N/m along the pen (z_z), L = 2.3567 N*m/rad about
# x and y, -psi_1 = -49 (x_ry) and +psi_2 = +49 (y_rx) N/rad; the free couplings z_rx, z_ry,
# rx_ry take the values of the springs K_xx = K_yy = 500, K_zz = 100 N/m on each finger (the
# four elements z_z, z_rx, z_ry, rx_ry come from the three axial springs only, so they cannot be
# chosen independently). Feasible.
space: spatial
compliance_center:
  position: [0.0, 0.0, -0.01]
  orientation: [0.0, 0.0, 0.0, 1.0]
contacts:
  - name: thumb
    position: [-0.003, 0.003, -0.028]
    orientation: [0.0, 0.0, 0.0, 1.0]
    model: point_with_friction
  - name: index
    position: [0.003, 0.003, -0.03]
    orientation: [0.0, 0.0, 0.0, 1.0]
    model: point_with_friction
  - name: middle
    position: [0.003, -0.003, -0.022]
    orientation: [0.0, 0.0, 0.0, 1.0]
    model: point_with_friction
  - name: saddle
    position: [-0.003, -0.003, -0.09]
    orientation: [0.0, 0.0, 0.0, 1.0]
    model: point_with_friction
    stiffness: [300.0, 300.0, 0.0]
desired_stiffness:
  - [0.0, 0.0, 0.0, 0.0, -49.0, 0.0]
  - [0.0, 0.0, 0.0, 49.0, 0.0, 0.0]
  - [0.0, 0.0, 300.0, 0.3, -0.3, 0.0]
  - [0.0, 49.0, 0.3, 2.3567, 0.0009, 0.0]
  - [-49.0, 0.0, -0.3, 0.0009, 2.3567, 0.0]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
weights:
  - [0.0, 1.0, 1.0, 1.0, 1.0, 0.0]
  - [1.0, 0.0, 1.0, 1.0, 1.0, 0.0]
  - [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
  - [1.0, 1.0, 1.0, 1.0, 1.0, 0.0]
  - [1.0, 1.0, 1.0, 1.0, 1.0, 0.0]
  - [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
