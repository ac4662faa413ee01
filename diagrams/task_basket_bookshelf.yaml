# Thesis 6.1, "place-a-basket-on-bookshelf": grasp the bottle on top of the bookshelf, put it into the
# basket in front of the shelf, then raise the basket by its handles with both arms and place it on the
# bookshelf's top (bookshelf.sdf's frame top, at (1.05, 0, 0.12) m here). The basket stands on a table
# in front of the shelf (Baxter cannot reach the floor).
# Both styluses rest: `drake-baxter task` hands them to the simulated operator (when the task
# has a plan). Sizes are assumptions (the thesis gives none): see models/scenes/. SI units.
name: task_basket_bookshelf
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
    - {file: table.sdf, name: table, X_WM: {xyz: [0.55, 0.0, -0.93]}}        # top at z = -0.10 m
    - {file: bookshelf.sdf, name: bookshelf, X_WM: {xyz: [0.9, 0.0, -0.93]}}  # behind the table, top at 0.12 m
  objects:
    - {file: bottle_white.sdf, name: white_bottle, X_WO: {xyz: [1.05, 0.0, 0.22]}, target: true}
    - {file: basket.sdf, name: basket, X_WO: {xyz: [0.55, 0.0, -0.10]}, target: true}
