# Thesis 6.1, "grip-a-bottle" with obstacles: the task of task_grip_bottle.yaml with two red
# bottles beside the white one (0.12 m from it, centre to centre). Grasp the white bottle on the table with the right arm, pass it to the
# left arm, and place it in the blue target circle (table.sdf's frame target_circle, at (0.65, 0.35,
# -0.10) m here). Both styluses rest: `drake-baxter task` hands them to the simulated operator.
# Sizes are assumptions (the thesis gives none): see models/scenes/*.sdf. SI units.
name: task_grip_bottle_obstacles
duration_s: 5.0
plant:
  time_step: 0.005   # the grasps hold as at 2 ms (docs/tasks.md, Speed), at 1.6x the speed
  contact_model: hydroelastic_with_fallback   # the gripper holds a bottle only with hydroelastic tips
  discrete_contact_approximation: lagged
command_link: {delay_s: 0.01}    # the default scenario's network, each way
feedback_link: {delay_s: 0.01}
collision:
  estimator: scene_graph   # force feedback from the scene's real geometry, the bottle to grasp excepted
arms:
  - side: right
  - side: left
scene:
  models:
    - {file: floor.sdf, name: floor, X_WM: {xyz: [0.0, 0.0, -0.93]}}   # under everything: what falls off lands
    - {file: table.sdf, name: table, X_WM: {xyz: [0.8, 0.0, -0.93]}}   # top at z = -0.10 m (floor at -0.93)
  objects:
    - {file: bottle_white.sdf, name: white_bottle, X_WO: {xyz: [0.65, -0.35, 0.0]}, target: true}
    - {file: bottle_red.sdf, name: red_bottle_1, X_WO: {xyz: [0.65, -0.23, 0.0]}}
    - {file: bottle_red.sdf, name: red_bottle_2, X_WO: {xyz: [0.77, -0.35, 0.0]}}
