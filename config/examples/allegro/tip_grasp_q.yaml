# Joint positions (rad) of the Allegro right hand for config/examples/allegro/tip_grasp.yaml:
# compliance_planner.demo.GRASP_POSTURE, fingers half closed, thumb opposed.
joint_0.0: 0.0
joint_1.0: 0.5
joint_2.0: 0.5
joint_3.0: 0.5
joint_4.0: 0.0
joint_5.0: 0.5
joint_6.0: 0.5
joint_7.0: 0.5
joint_8.0: 0.0
joint_9.0: 0.5
joint_10.0: 0.5
joint_11.0: 0.5
joint_12.0: 1.39
joint_13.0: 0.3
joint_14.0: 1.2
joint_15.0: 0.4
