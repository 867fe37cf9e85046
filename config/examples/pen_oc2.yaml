# Writing with a pen, thumb + index + middle finger + the saddle as a passive virtual finger,
# compliance centre O_c2 between the fingers and the saddle (paper Fig. 8-10, eq. 26-28).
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
# O_c2 = (0, 0, -0.050) m: the three fingers lie in front of it (r_z > 0), the saddle behind
# (r_z = -0.04 m): K_xry = +z_1 K_1xx + z_2 K_2xx + z_3 K_3xx - z_4 K_4xx (eq. 26) and
# K_yrx = -z_1 K_1yy - z_2 K_2yy - z_3 K_3yy + z_4 K_4yy (eq. 27). The paper calls them free
# ("the positions of z have different signs"); but the opposite sign comes only from the
# passive saddle, so over the planned springs the x_ry row is all positive and the y_rx row all
# negative: our classification is `positive` / `negative`, and the saddle shifts the reachable
# range to K_xry >= -z_4 K_4xx = -12 N/rad, K_yrx <= +12 N/rad. Zero, the point of eq. 28, is
# reachable; arbitrary values are not (they would be if the saddle's springs were planned).
#
# Desired stiffness (eq. 28): weights 0 on the (x) elements (x_x, y_y, the rz row); zero where
# eq. 28 has 0, and K_xry = K_yrx = 0 to remove the translation caused by tilting; S = 300 N/m
# (z_z), L = 0.7763 N*m/rad about x and y; the free couplings z_rx, z_ry, rx_ry take the values
# of the springs K_xx = K_yy = (200, 100, 200), K_zz = 100 N/m (thumb, index, middle). Feasible.
space: spatial
compliance_center:
  position: [0.0, 0.0, -0.05]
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
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 300.0, 0.3, -0.3, 0.0]
  - [0.0, 0.0, 0.3, 0.7763, 0.0009, 0.0]
  - [0.0, 0.0, -0.3, 0.0009, 0.7763, 0.0]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
weights:
  - [0.0, 1.0, 1.0, 1.0, 1.0, 0.0]
  - [1.0, 0.0, 1.0, 1.0, 1.0, 0.0]
  - [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
  - [1.0, 1.0, 1.0, 1.0, 1.0, 0.0]
  - [1.0, 1.0, 1.0, 1.0, 1.0, 0.0]
  - [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
