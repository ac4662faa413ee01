# Thesis 6.1, "open-a-cabinet": open the cabinet's hinged door by its handle (the thesis hooked it with
# the right gripper; here the right gripper's fingers close on the round handle bar), then grasp the
# bottle inside and place it on the higher shelf's marked square (cabinet.sdf's frame shelf_target,
# at (0.74, -0.35, 0.04) m here).
# Both styluses rest: `drake-baxter task` hands them to the simulated operator. Sizes are
# assumptions (the thesis gives none): see models/scenes/cabinet.sdf. SI units.
name: task_open_cabinet
duration_s: 5.0
plant:
  time_step: 0.005   # the grasps hold as at 2 ms (docs/tasks.md, Speed), at 1.6x the speed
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
    - {file: floor.sdf, name: floor, X_WM: {xyz: [0.0, 0.0, -0.93]}}   # under everything: what falls off lands
    # front face at x = 0.62 m in front of the right arm, the door's hinge at (0.60, -0.18) m;
    # lower compartment floor at z = -0.28 m. The door is touched on purpose: no collision.
    - {file: cabinet.sdf, name: cabinet, X_WM: {xyz: [0.62, -0.35, -0.93]}, targets: [door]}
  objects:
    - {file: bottle_white.sdf, name: white_bottle, X_WO: {xyz: [0.74, -0.35, -0.18]}, target: true}
