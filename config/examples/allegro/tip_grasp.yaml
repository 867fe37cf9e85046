# The Allegro right hand's tip grasp of the demo (compliance_planner.demo.GRASP_POSTURE,
# joint positions in tip_grasp_q.yaml): each fingertip touches the object at its tip link's
# origin, the contact z axis (inward normal) pointing at the fingertips' centroid, which is the
# compliance centre. Positions in the hand's base frame (palm_link), m; orientations (x, y, z,
# w) of the contact frames in the base frame. Made from demo.scenario_grasp (positions rounded
# to 1 um, quaternions to 1e-9).
#
# Desired: 300 N/m along x, y and z of the compliance frame, the rotational block don't care
# (weight 0): four point contacts with translational springs realise it (feasible). Run:
#   compliance-planner gains config/examples/allegro/tip_grasp.yaml \
#     --hand config/allegro_right.yaml --joint-positions config/examples/allegro/tip_grasp_q.yaml
space: spatial
compliance_center:
  position: [0.078941, 0.001726, 0.067681]
  orientation: [0.0, 0.0, 0.0, 1.0]
contacts:
  - name: index
    position: [0.084835, 0.051033, 0.084555]
    orientation: [0.811502320, -0.048329095, -0.034620400, 0.581317220]
    model: point_with_friction
  - name: middle
    position: [0.084835, 0.000000, 0.087126]
    orientation: [-0.694265435, -0.703407001, 0.072239815, 0.134147331]
    model: point_with_friction
  - name: ring
    position: [0.084835, -0.051033, 0.084555]
    orientation: [0.044874383, -0.805884517, -0.589456605, 0.032822943]
    model: point_with_friction
  - name: thumb
    position: [0.061259, 0.006904, 0.014487]
    orientation: [-0.078491150, 0.146204842, -0.691826672, 0.702736892]
    model: point_with_friction
desired_stiffness:
  - [300.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  - [0.0, 300.0, 0.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 300.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
weights:
  - [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]
  - [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]
  - [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
