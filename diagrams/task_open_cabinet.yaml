# Thesis 6.1, "open-a-cabinet": open the cabinet's hinged door by its handle (the thesis hooked it with
# the right gripper), then grasp the bottle inside and place it on the higher shelf (cabinet.sdf's frame
# shelf_target, at (0.8, -0.3, -0.01) m here).
# Both styluses rest: `drake-baxter task` hands them to the simulated operator (when the task
# has a plan). Sizes are assumptions (the thesis gives none): see models/scenes/cabinet.sdf. SI units.
name: task_open_cabinet
duration_s: 5.0
plant:
  time_step: 0.002
  contact_model: hydroelastic_with_fallback
  discrete_contact_approximation: lagged
command_link: {delay_s: 0.01}    # the default scenario's network, each way
feedback_link: {delay_s: 0.01}
collision:
  estimator: scene_graph
arms:
  - side: right
  - side: left
scene:
  models:
    # front face at x = 0.6 m, in front of the right arm; lower compartment floor at z = -0.33 m
    - {file: cabinet.sdf, name: cabinet, X_WM: {xyz: [0.6, -0.3, -0.93]}}
  objects:
    - {file: bottle_white.sdf, name: white_bottle, X_WO: {xyz: [0.8, -0.3, -0.23]}, target: true}
